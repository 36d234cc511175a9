"""Run one gait on any ``Robot`` and measure it: the synchronous trial loop.

The loop ticks at ``tick_hz`` on the robot's clock: read joints and hub,
write the next targets, sleep until the next tick. Targets are precomputed
for every tick (the gait is a pure function of time). A trial starts with an
unscored warm-up of ``warmup_periods``; then ``periods`` periods are scored by
Eq. 2 (``hilgait.trials.fitness``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hilgait.gait.controller import GaitTiming, joint_trajectory
from hilgait.robot.interface import Odometer, Robot
from hilgait.trials.fitness import fitness


@dataclass(frozen=True)
class TrialConfig:
    periods: int = 12
    warmup_periods: int = 2
    tick_hz: float = 100.0
    timing: GaitTiming = GaitTiming()

    def __post_init__(self) -> None:
        if self.periods < 1 or self.warmup_periods < 0:
            raise ValueError(f"periods must be >= 1 and warmup_periods >= 0, got {self.periods}, {self.warmup_periods}")
        ticks = self.timing.period * self.tick_hz
        if not self.tick_hz > 0 or abs(ticks - round(ticks)) > 1e-9:
            raise ValueError(f"tick_hz x period must be a whole number of ticks, got {self.tick_hz} Hz x {self.timing.period} s")

    @property
    def ticks_per_period(self) -> int:
        return round(self.timing.period * self.tick_hz)


@dataclass(frozen=True)
class TrialResult:
    fitness: float  # Eq. 2 summed over the scored periods (see hilgait.trials.fitness)
    distance: float  # m, arc distance walked in the scored periods
    speed: float  # m/s, distance / scored duration
    joint_travel: float  # rad, summed |dq| over all joints in the scored periods
    clamped: int  # (tick x leg) targets clamped to the workspace or joint limits
    period_distance: tuple[float, ...]  # m, per scored period

    def to_dict(self) -> dict:
        return asdict(self)


def score_ticks(config: TrialConfig, positions: np.ndarray, arc: np.ndarray, pitch: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per scored period: distance (m), joint travel (rad) and mean |pitch| (rad) from per-tick records.

    Period i spans ticks [s, e] with s = (warmup + i) * n, e = s + n: distance is
    arc[e] - arc[s], travel is sum |q[t+1] - q[t]| over the period, pitch is the
    mean |pitch| over its ticks.
    """
    n = config.ticks_per_period
    starts = (config.warmup_periods + np.arange(config.periods)) * n
    dpos = arc[starts + n] - arc[starts]
    step = np.abs(np.diff(positions, axis=0)).sum(axis=1)
    travel = np.array([step[s : s + n].sum() for s in starts])
    angle = np.array([np.abs(pitch[s : s + n]).mean() for s in starts])
    return dpos, travel, angle


def run_trial(robot: Robot, odometer: Odometer, genome: object, config: TrialConfig = TrialConfig()) -> TrialResult:
    """Walk ``genome`` on ``robot`` (already entered) and score it from ``odometer``."""
    n = config.ticks_per_period
    total = (config.warmup_periods + config.periods) * n
    times = np.arange(total + 1) / config.tick_hz
    traj = joint_trajectory(genome, robot.morphology, times, config.timing)
    scored = joint_trajectory(genome, robot.morphology, times[config.warmup_periods * n : -1], config.timing)
    positions = np.empty((total + 1, traj.q.shape[1]))
    arc = np.empty(total + 1)
    pitch = np.empty(total + 1)
    clock = robot.clock
    t0 = clock.now()
    for k in range(total + 1):
        positions[k] = robot.read().position
        hub = odometer.read()
        arc[k], pitch[k] = hub.arc, hub.pitch
        if k < total:
            robot.write(traj.q[k + 1])
            clock.sleep_until(t0 + times[k + 1])
    return result_from_ticks(config, positions, arc, pitch, scored.clamped)


def result_from_ticks(config: TrialConfig, positions: np.ndarray, arc: np.ndarray, pitch: np.ndarray, clamped: int) -> TrialResult:
    """Score a trial's per-tick records (Eq. 2 over the scored periods) into its result."""
    dpos, travel, angle = score_ticks(config, positions, arc, pitch)
    dist = float(dpos.sum())
    return TrialResult(
        fitness=fitness(dpos, travel, angle),
        distance=dist,
        speed=dist / (config.periods * config.timing.period),
        joint_travel=float(travel.sum()),
        clamped=clamped,
        period_distance=tuple(float(d) for d in dpos),
    )
