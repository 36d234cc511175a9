"""A trial's result: per-tick records scored by Eq. 2 (``fitness``) over the scored periods."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.morphology import Morphology
from hilgait.trial.fitness import fitness
from hilgait.trial.plan import TrialConfig


@dataclass(frozen=True)
class TrialResult:
    fitness: float  # Eq. 2 summed over the scored periods (see hilgait.trial.fitness)
    distance: float  # m, arc distance walked in the scored periods
    speed: float  # m/s, distance / scored duration
    joint_travel: float  # rad, summed |dq| over all joints in the scored periods
    clamped: int  # (tick x leg) targets clamped to the workspace or joint limits
    period_distance: tuple[float, ...]  # m, per scored period

    def to_dict(self) -> dict:
        return asdict(self)


def at_ticks(positions: np.ndarray, read_t: np.ndarray, tick_t: np.ndarray) -> np.ndarray:
    """Every joint's position at every tick from the reads the bus made (NaN: not read in that tick).

    A driver on a slow bus reads the servos round robin: joint j was read at
    read_t[k, j] (s) when positions[k, j] is finite. Each joint is linearly
    interpolated between its own reads, at the ticks' times, and held at its
    first and last read beyond them, so Eq. 2's joint travel sums real
    movement, never a held value's jump. A joint never read stays NaN.
    """
    positions = np.asarray(positions, dtype=float)
    if np.isfinite(positions).all():
        return positions
    out = np.full_like(positions, np.nan)
    stamps = np.broadcast_to(np.asarray(read_t, dtype=float), positions.shape)
    for j in range(positions.shape[1]):
        ok = np.isfinite(positions[:, j]) & np.isfinite(stamps[:, j])
        if ok.any():
            t, q = stamps[ok, j], positions[ok, j]
            order = np.argsort(t, kind="stable")
            out[:, j] = np.interp(tick_t, t[order], q[order])
    return out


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


def standing_result(config: TrialConfig, morph: Morphology, genome: np.ndarray) -> TrialResult:
    """The score of a genome that never walked: zero distance, the gait's own commanded joint travel.

    For a genome that keeps failing for reasons of its own (it blocks a joint, it overheats a
    servo): Eq. 2 with dpos = 0 and the travel the gait commands, the worst a standing robot
    doing this gait would score, so the optimizer learns to avoid it.
    """
    n = config.ticks_per_period
    total = (config.warmup_periods + config.periods) * n
    q = joint_trajectory(genome, morph, np.arange(total + 1) / config.tick_hz, config.timing).q
    zeros = np.zeros(total + 1)
    dpos, travel, angle = score_ticks(config, q, zeros, zeros)
    return TrialResult(
        fitness=fitness(dpos, travel, angle), distance=0.0, speed=0.0, joint_travel=float(travel.sum()), clamped=0, period_distance=tuple(0.0 for _ in dpos),
    )
