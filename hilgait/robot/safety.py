"""Safety policy as data, and the pure checks the driver applies on every path.

Numbers (AX-18A; DyRET invalidated trials above 70 C and cooled to 50 C):

* goals: clamped to the joint limits in rad, then to the CW/CCW tick limits,
  inside the driver's only write path; the servo's EEPROM limits are set to
  the same ticks, so even a raw write cannot pass them;
* heat: refuse to start a trial above ``start_max_c`` = 60 C; rest (torque
  off) when a servo is above ``warm_c`` = 55 C until all are at or below
  ``cool_c`` = 50 C; stop a running trial at ``stop_c`` = 70 C (the AX itself
  shuts down at 75 C);
* voltage (3S LiPo): refuse to start outside [10.5, 12.8] V, stop outside
  [10.0, 13.0] V;
* load: stop a blocked joint: a servo that holds >= 95 % of its torque limit
  while >= 0.05 rad from its goal, neither moving nor closing on it by more
  than 0.02 rad, for 1.5 s of its own continuous readings (``blocked_joints``;
  a joint working hard, in the move-in or in stance, moves or closes in well
  under a 1 s gait period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilgait.robot.errors import LoadStop, ThermalStop, VoltageStop


@dataclass(frozen=True)
class SafetyPolicy:
    start_max_c: float = 60.0
    warm_c: float = 55.0
    cool_c: float = 50.0
    stop_c: float = 70.0
    start_volts: tuple[float, float] = (10.5, 12.8)
    run_volts: tuple[float, float] = (10.0, 13.0)
    stall_fraction: float = 0.95
    stall_s: float = 1.5
    stall_error_rad: float = 0.05  # at least this far from its goal (~3 deg; a real AX-18 needs ~9 deg for full torque)
    stall_move_rad: float = 0.02  # progress: moved, or closed on its goal, by more than this (~4 ticks: noise, backlash)
    stall_gap_s: float = 0.75  # readings of one servo further apart than this do not make one stall


@dataclass(frozen=True)
class Telemetry:
    """Per-servo health in joint order (SI): temperature C, supply V, load N m (signed, joint frame).

    For the blocked-joint watch, the driver adds per servo when its load was
    read (``sampled_t``, s; NaN never), its present position then and the goal
    it was holding then (rad, joint frame); None where not known.
    """

    t: float
    ids: tuple[int, ...]
    temperature_c: np.ndarray
    voltage_v: np.ndarray
    load_nm: np.ndarray
    sampled_t: np.ndarray | None = None
    position_rad: np.ndarray | None = None
    goal_rad: np.ndarray | None = None


@dataclass(frozen=True)
class StallWatch:
    """Per servo (NaN: none): its last reading's time, and when, where and how far from its goal its stall began."""

    seen: np.ndarray  # s, time of the servo's latest reading taken into account
    since: np.ndarray  # s, start of the current stall (NaN: not stalled)
    position: np.ndarray  # rad, present position at the start of the stall
    error: np.ndarray  # rad, |goal - present| at the start of the stall

    @classmethod
    def idle(cls, n: int) -> StallWatch:
        nan = np.full(n, np.nan)
        return cls(nan, nan.copy(), nan.copy(), nan.copy())


def clamp_targets(targets: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Validate (shape, finite) and clamp joint targets to [lower, upper] rad."""
    q = np.asarray(targets, dtype=float)
    if q.shape != lower.shape or not np.isfinite(q).all():
        raise ValueError(f"targets must be {lower.shape[0]} finite joint angles in rad; got {targets!r}")
    return np.minimum(np.maximum(q, lower), upper)


def _hot(tel: Telemetry, limit: float) -> str:
    return ", ".join(f"servo {i} {c:.0f} C" for i, c in zip(tel.ids, tel.temperature_c) if c > limit)


def check_start(tel: Telemetry, policy: SafetyPolicy) -> None:
    """Refuse to start a trial when a servo is too hot or the supply is outside the start window."""
    if (tel.temperature_c > policy.start_max_c).any():
        raise ThermalStop(
            f"refusing to start: {_hot(tel, policy.start_max_c)} (above {policy.start_max_c:.0f} C); let the servos cool to {policy.cool_c:.0f} C"
        )
    lo, hi = policy.start_volts
    v = float(np.min(tel.voltage_v)), float(np.max(tel.voltage_v))
    if v[0] < lo or v[1] > hi:
        raise VoltageStop(f"refusing to start: supply reads {v[0]:.1f}-{v[1]:.1f} V, outside {lo}-{hi} V; charge or replace the battery")


def needs_rest(tel: Telemetry, policy: SafetyPolicy) -> bool:
    """Between trials: rest when any servo is warmer than ``warm_c``."""
    return bool((tel.temperature_c > policy.warm_c).any())


def cool_enough(tel: Telemetry, policy: SafetyPolicy) -> bool:
    return bool((tel.temperature_c <= policy.cool_c).all())


def blocked_joints(watch: StallWatch, tel: Telemetry, policy: SafetyPolicy, torque_limit_nm: float) -> tuple[StallWatch, np.ndarray]:
    """Update the stall watch with every servo's new reading; returns it and which servos are blocked.

    The rule, per servo i, on each of its readings (time t, load L, present p,
    goal g, error e = |g - p|):

    * straining: |L| >= stall_fraction x torque limit and e >= stall_error_rad;
    * a stall begins at the first straining reading (t0, p0, e0) and goes on
      while the servo keeps straining, makes no progress (|p - p0| <=
      stall_move_rad and e >= e0 - stall_move_rad: not moving, error not
      shrinking) and its readings are at most stall_gap_s apart; progress
      starts a new stall at this reading, anything else ends it;
    * blocked: t - t0 >= stall_s within one stall.

    A servo whose ``sampled_t`` is not newer than ``watch.seen`` is left as it
    is (no new reading: a stale load is no evidence). Without positions (no
    ``sampled_t``) nothing is ever blocked.
    """
    n = len(tel.ids)
    if tel.sampled_t is None or tel.position_rad is None or tel.goal_rad is None:
        return watch, np.zeros(n, dtype=bool)
    # Per servo in scalar arithmetic (it runs every control tick on six servos; the array form's comparisons and
    # differences are the same IEEE operations: the same watch to the bit, tests/test_dry_run_speed_paths.py).
    strain, gap, move = policy.stall_fraction * torque_limit_nm, policy.stall_gap_s, policy.stall_move_rad
    columns = (tel.sampled_t, watch.seen, watch.since, watch.position, watch.error, tel.load_nm, tel.position_rad, tel.goal_rad)
    seen, since, position, error, stuck = [], [], [], [], []
    for t, t_seen, t_since, p_since, e_since, load, p, goal in zip(*(np.asarray(c, dtype=float).tolist() for c in columns)):
        fresh = math.isfinite(t) and not t <= t_seen  # NaN seen: any reading is new
        e = abs(goal - p)
        straining = abs(load) >= strain and e >= policy.stall_error_rad
        going = not math.isnan(t_since) and t - t_seen <= gap
        progress = abs(p - p_since) > move or e < e_since - move
        carry = fresh and straining and going and not progress  # the same stall goes on
        begin = fresh and straining and not carry  # a new stall starts here
        end = fresh and not straining
        if begin:
            t_since, p_since, e_since = t, p, e
        elif end:
            t_since = p_since = e_since = math.nan
        seen.append(t if fresh else t_seen)
        since.append(t_since)
        position.append(p_since)
        error.append(e_since)
        stuck.append(fresh and straining and t - t_since >= policy.stall_s)
    watch = StallWatch(seen=np.array(seen), since=np.array(since), position=np.array(position), error=np.array(error))
    return watch, np.array(stuck, dtype=bool)


def check_running(tel: Telemetry, policy: SafetyPolicy, watch: StallWatch, torque_limit_nm: float) -> StallWatch:
    """Stop a running trial on heat, voltage or a blocked joint (``blocked_joints``); returns the updated stall watch."""
    if (tel.temperature_c >= policy.stop_c).any():
        raise ThermalStop(f"stopping: {_hot(tel, policy.stop_c - 1e-9)} (limit {policy.stop_c:.0f} C); rest the robot until it is at {policy.cool_c:.0f} C")
    lo, hi = policy.run_volts
    bad = (tel.voltage_v < lo) | (tel.voltage_v > hi)
    if bad.any():
        raise VoltageStop(f"stopping: supply {float(tel.voltage_v[bad][0]):.1f} V outside {lo}-{hi} V; charge or replace the battery")
    watch, stuck = blocked_joints(watch, tel, policy, torque_limit_nm)
    if stuck.any():
        names = ", ".join(str(i) for i, s in zip(tel.ids, stuck) if s)
        raise LoadStop(
            f"stopping: servo {names} held its torque limit for {policy.stall_s} s without moving or closing on its goal "
            f"(a blocked joint): free it and check the gait"
        )
    return watch
