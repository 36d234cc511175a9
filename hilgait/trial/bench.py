"""The servo bench (``twin record --bench``): the robot lifted off the floor, the hub locked; per-joint steps and chirps.

Identifying the servo law where the body and the floor cannot trade off
against it (as Rhoban's bam does on a pendulum bench): one joint moves, the
others hold, at several amplitudes, speed caps and torque limits. A bench
trial is logged in the trial-log format (``trial.log``) with a
``bench`` table in its header (what moved, how, under which limits) and
``world = "lifted"``; ``twin fit`` replays it on a lifted twin.

The design (``bench_design``), per joint, around a hanging pose (every joint
as near 0 as leaves room for the largest amplitude inside its limits: the legs
hang straight, their feet below the floor line, so a robot standing on the
floor cannot follow it):

* steps of ``amplitudes`` (centre -> +a -> -a -> centre, each held ``STEP_HOLD_S``);
* one chirp of the largest amplitude, ``CHIRP_F0``-``CHIRP_F1`` Hz over ``CHIRP_S``;
* each at every torque limit (fractions of the AX-18's stall torque) and the
  steps at every speed cap (rad/s; inf = the servo's own maximum).

Every goal stays ``LIMIT_MARGIN_RAD`` inside the joint's limits. A bench log
is refused (``check_bench``, naming the file) when its hub moved or its feet
touched the floor.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hilgait.clock import Clock
from hilgait.gait.controller import GaitTiming
from hilgait.gait.ik import leg_fk
from hilgait.morphology import AX18_STALL_TORQUE_NM, Morphology
from hilgait.robot.interface import JointState, Odometer
from hilgait.trial.log import LogError, TickRecorder, TrialRecord, expected_ticks, trial_settings
from hilgait.trial.plan import TrialConfig

WORLD = "lifted"  # a bench log's header["world"]
TICK_HZ = 100.0
STEP_HOLD_S = 0.5  # each level of a step is held this long (a step settles in ~0.2 s)
CHIRP_S = 3.0
CHIRP_F0, CHIRP_F1 = 0.3, 3.0  # Hz, a linear chirp
LIMIT_MARGIN_RAD = math.radians(3.0)  # goals stay this far inside each joint's limits
MOVE_S = 1.0  # into each trial's start pose, ramped (not logged)
SETTLE_S = 0.5  # then held, so the log starts at rest
HUB_MOVED_M = 0.005  # a bench log whose hub arc moved more than this (m) ...
HUB_PITCHED_RAD = math.radians(1.0)  # ... or whose beam pitched more than this was not on a locked hub
FLOOR_GOAL_M = 0.02  # ticks whose goal puts a foot this far below the floor line ...
FLOOR_REACHED_M = 0.005  # ... and where a lifted robot's foot followed it at least this far
TOUCHED_FRACTION = 0.5  # more than this fraction of them not followed: the feet touched


@dataclass(frozen=True)
class BenchTrial:
    """One bench trial: the goals per tick (K x J, the start pose first), which joint moves, how, under which limits."""

    kind: str  # "step" | "chirp"
    joint: str
    amplitude_rad: float
    torque_limit_nm: float
    speed_limit_rad_s: float  # inf: no cap
    goals: np.ndarray

    @property
    def duration_s(self) -> float:
        return (len(self.goals) - 1) / TICK_HZ

    def config(self) -> TrialConfig:
        """Its trial settings: one 'period' over the whole trial, no warm-up (the log's replay and loss settings)."""
        return TrialConfig(periods=1, warmup_periods=0, tick_hz=TICK_HZ, timing=GaitTiming(self.duration_s, 0.5))

    def header(self, morph_name: str) -> dict[str, Any]:
        cfg = self.config()
        return {
            "morphology": morph_name, "genome": None, "trial": trial_settings(cfg), "expected_ticks": expected_ticks(cfg), "world": WORLD,
            "bench": {
                "kind": self.kind, "joint": self.joint, "amplitude_rad": self.amplitude_rad, "torque_limit_nm": self.torque_limit_nm,
                "speed_limit_rad_s": None if math.isinf(self.speed_limit_rad_s) else self.speed_limit_rad_s,
            },
        }


def hanging_pose(morph: Morphology, amplitude_rad: float) -> np.ndarray:
    """The bench's rest pose: every joint as near 0 (a straight, hanging leg) as leaves ``amplitude_rad`` of room inside its limits."""
    room = amplitude_rad + LIMIT_MARGIN_RAD
    return np.clip(0.0, np.asarray(morph.lower) + room, np.asarray(morph.upper) - room)


def bench_design(
    morph: Morphology, amplitudes_deg: Sequence[float] = (5.0, 15.0), speeds_rad_s: Sequence[float] = (math.inf, 2.0),
    torque_fractions: Sequence[float] = (1.0, 0.5), joints: Sequence[str] | None = None,
) -> list[BenchTrial]:
    """The bench's trials, in order (see the module docstring); amplitudes are cut to fit inside each joint's limits.

    ``joints``: default the left leg's (every servo is an AX-18A under the same constants: one leg identifies them,
    in half the time; give all six to see whether the legs differ)."""
    names = tuple((j for j in morph.joint_names if j.startswith("left_")) if joints is None else joints)
    bad = [j for j in names if j not in morph.joint_names]
    if bad:
        raise ValueError(f"no joint {bad[0]!r} on the {morph.name} robot ({', '.join(morph.joint_names)})")
    if not amplitudes_deg or min(amplitudes_deg) <= 0 or not torque_fractions or not all(0 < f <= 1 for f in torque_fractions):
        raise ValueError("bench amplitudes must be > 0 deg and torque fractions in (0, 1]")
    c = hanging_pose(morph, math.radians(max(amplitudes_deg)))
    lower, upper = np.asarray(morph.lower) + LIMIT_MARGIN_RAD, np.asarray(morph.upper) - LIMIT_MARGIN_RAD
    step_ticks = round(STEP_HOLD_S * TICK_HZ)
    out: list[BenchTrial] = []
    for name in names:
        j = morph.joint_names.index(name)
        room = float(min(upper[j] - c[j], c[j] - lower[j]))
        amps = sorted({min(math.radians(a), room) for a in amplitudes_deg})
        for frac in torque_fractions:
            tau = frac * AX18_STALL_TORQUE_NM
            for a in amps:
                levels = np.repeat([0.0, a, -a, 0.0], step_ticks)
                for w in speeds_rad_s:
                    out.append(BenchTrial("step", name, a, tau, float(w), _goals(c, j, np.concatenate([[0.0], levels]))))
            t = np.arange(round(CHIRP_S * TICK_HZ) + 1) / TICK_HZ
            phase = 2 * math.pi * (CHIRP_F0 * t + (CHIRP_F1 - CHIRP_F0) * t**2 / (2 * CHIRP_S))  # f(t) = f0 + (f1 - f0) t / T
            out.append(BenchTrial("chirp", name, amps[-1], tau, math.inf, _goals(c, j, amps[-1] * np.sin(phase))))
    return out


def _goals(centre: np.ndarray, j: int, offsets: np.ndarray) -> np.ndarray:
    g = np.tile(centre, (len(offsets), 1))
    g[:, j] += offsets
    return g


class BenchRobot(Protocol):
    """What the bench drives: a robot whose servos can be held under a torque limit and a speed cap."""

    @property
    def morphology(self) -> Morphology: ...

    @property
    def clock(self) -> Clock: ...

    def limited(self, torque_limit_nm: float, speed_limit_rad_s: float) -> contextlib.AbstractContextManager[None]:
        """Torque on under these limits inside the block; torque off on every way out."""
        ...

    def read(self) -> JointState: ...

    def loads(self, since: float) -> np.ndarray:
        """N m per joint read at or after ``since`` (NaN where none was)."""
        ...

    def write(self, targets: np.ndarray) -> None: ...


def run_bench_trial(robot: BenchRobot, odometer: Odometer, trial: BenchTrial) -> TrialRecord:
    """Move into the trial's start pose (ramped, then held), then log every tick of its goals, as the trial loop does."""
    morph = robot.morphology
    cfg = trial.config()
    rec = TickRecorder(morph.joint_names, expected_ticks(cfg), np.asarray(morph.lower), np.asarray(morph.upper))
    clock = robot.clock
    goals = trial.goals
    with robot.limited(trial.torque_limit_nm, trial.speed_limit_rad_s):
        _move_to(robot, goals[0])
        t0 = clock.now()
        rec.start(t0)
        for k in range(len(goals)):
            tick_start = clock.now()
            state = robot.read()
            rec.read(k, state.t, state.position, state.t if state.read_t is None else state.read_t, state.effort)
            rec.loads(k, robot.loads(tick_start))
            hub = odometer.read()
            rec.hub(k, hub.t, hub.arc, hub.sigma, hub.pitch)
            if k + 1 < len(goals):
                rec.wrote(k, clock.now(), goals[k + 1])
                robot.write(goals[k + 1])
                clock.sleep_until(t0 + (k + 1) / TICK_HZ)
    return rec.record({**trial.header(morph.name), "valid": True, "reason": None})


def _move_to(robot: BenchRobot, pose: np.ndarray) -> None:
    """Ramp the goals from where the joints are to ``pose`` over ``MOVE_S``, then hold it ``SETTLE_S``."""
    clock = robot.clock
    q = robot.read().position
    start = np.where(np.isfinite(q), q, pose)
    t0 = clock.now()
    n = round((MOVE_S + SETTLE_S) * TICK_HZ)
    for k in range(1, n + 1):
        s = min(1.0, k / (MOVE_S * TICK_HZ))
        robot.write(start + (pose - start) * s)
        clock.sleep_until(t0 + k / TICK_HZ)
        robot.read()


# -- the refusals ---------------------------------------------------------------------
def is_bench(rec: TrialRecord) -> bool:
    return isinstance(rec.header.get("bench"), dict)


def foot_depth(morph: Morphology, q: np.ndarray) -> np.ndarray:
    """(T, 2) m: each leg's lowest point below its hip (per row of joint angles), the sole's corners or the shank's tip."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = morph.joints_per_leg
    out = np.empty((len(q), 2))
    for leg in range(2):
        q1, q2 = q[:, leg * n], q[:, leg * n + 1]
        ankle = leg_fk(q1, q2, morph.thigh, morph.shank)
        if not morph.has_ankle:
            out[:, leg] = ankle[:, 1]
            continue
        phi = q1 - q2 + q[:, leg * n + 2]  # the foot's angle to the ground (0 flat, positive: toe up)
        down_y, fwd_y = np.cos(phi), -np.sin(phi)
        base = ankle[:, 1] + morph.foot_height * down_y
        out[:, leg] = np.maximum(base + morph.foot_toe * fwd_y, base - morph.foot_heel * fwd_y)
    return out


def check_bench(rec: TrialRecord, source: object, morph: Morphology) -> None:
    """Refuse (``LogError`` naming ``source``) a bench log whose hub moved or whose feet touched the floor."""
    if rec.header.get("world") != WORLD:
        raise LogError(f"trial log {source}: a bench log must say world = {WORLD!r} (the robot lifted, the hub locked)")
    arc, pitch = rec.arc.astype(float), rec.pitch.astype(float)
    arc_moved = float(np.nanmax(np.abs(arc - arc[0]))) if len(arc) and np.isfinite(arc).any() else 0.0
    pitched = float(np.nanmax(np.abs(pitch - pitch[0]))) if len(pitch) and np.isfinite(pitch).any() else 0.0
    if arc_moved > HUB_MOVED_M or pitched > HUB_PITCHED_RAD:
        raise LogError(
            f"trial log {source}: a bench log whose hub moved ({arc_moved * 1000:.0f} mm along the circle, {math.degrees(pitched):.1f} deg of pitch)",
            "lock the hub (clamp the beam at both axes) and lift the robot clear of the floor, then record the bench again",
        )
    floor = morph.stance_height
    goal, q = rec.goal.astype(float), _last_read(rec.q.astype(float))
    have = np.isfinite(goal).all(axis=1) & np.isfinite(q).all(axis=1)
    deep_goal = foot_depth(morph, goal[have]) > floor + FLOOR_GOAL_M
    if not deep_goal.any():
        raise LogError(
            f"trial log {source}: a bench log that never sends a foot below the floor line: it cannot show the robot was lifted",
            "record it with `hilgait twin record --bench` (its poses hang the legs)",
        )
    followed = foot_depth(morph, q[have]) > floor + FLOOR_REACHED_M
    missed = float(np.mean(~followed[deep_goal]))
    if missed > TOUCHED_FRACTION:
        raise LogError(
            f"trial log {source}: the feet touched the floor (in {missed:.0%} of the ticks that hang a leg below the floor line, it stayed above it)",
            "lift the robot clear of the floor (feet at least 10 cm above it), lock the hub, and record the bench again",
        )


def _last_read(q: np.ndarray) -> np.ndarray:
    """Each joint's latest reading at every tick (a bus read round robin leaves NaN between reads)."""
    out = q.copy()
    for k in range(1, len(out)):
        gap = ~np.isfinite(out[k])
        out[k, gap] = out[k - 1, gap]
    return out
