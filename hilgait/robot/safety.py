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
* load: stop if a servo holds >= 95 % of its torque limit for 1.5 s (stalled).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hilgait.robot.faults import LoadStop, ThermalStop, VoltageStop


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


@dataclass(frozen=True)
class Telemetry:
    """Per-servo health in joint order (SI): temperature C, supply V, load N m (signed, joint frame)."""

    t: float
    ids: tuple[int, ...]
    temperature_c: np.ndarray
    voltage_v: np.ndarray
    load_nm: np.ndarray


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
        raise ThermalStop(f"refusing to start: {_hot(tel, policy.start_max_c)} (above {policy.start_max_c:.0f} C); let the servos cool to {policy.cool_c:.0f} C")
    lo, hi = policy.start_volts
    v = float(np.min(tel.voltage_v)), float(np.max(tel.voltage_v))
    if v[0] < lo or v[1] > hi:
        raise VoltageStop(f"refusing to start: supply reads {v[0]:.1f}-{v[1]:.1f} V, outside {lo}-{hi} V; charge or replace the battery")


def needs_rest(tel: Telemetry, policy: SafetyPolicy) -> bool:
    """Between trials: rest when any servo is warmer than ``warm_c``."""
    return bool((tel.temperature_c > policy.warm_c).any())


def cool_enough(tel: Telemetry, policy: SafetyPolicy) -> bool:
    return bool((tel.temperature_c <= policy.cool_c).all())


def check_running(tel: Telemetry, policy: SafetyPolicy, stalled_since: np.ndarray, torque_limit_nm: float) -> np.ndarray:
    """Stop a running trial on heat, voltage or a stalled joint; returns the updated stall timers.

    ``stalled_since[i]`` is the time servo i first held >= stall_fraction of its
    torque limit (NaN when it is not stalled).
    """
    if (tel.temperature_c >= policy.stop_c).any():
        raise ThermalStop(f"stopping: {_hot(tel, policy.stop_c - 1e-9)} (limit {policy.stop_c:.0f} C); rest the robot until it is at {policy.cool_c:.0f} C")
    lo, hi = policy.run_volts
    bad = (tel.voltage_v < lo) | (tel.voltage_v > hi)
    if bad.any():
        raise VoltageStop(f"stopping: supply {float(tel.voltage_v[bad][0]):.1f} V outside {lo}-{hi} V; charge or replace the battery")
    over = np.abs(tel.load_nm) >= policy.stall_fraction * torque_limit_nm
    since = np.where(over, np.where(np.isnan(stalled_since), tel.t, stalled_since), np.nan)
    stuck = over & (tel.t - since >= policy.stall_s)
    if stuck.any():
        names = ", ".join(str(i) for i, s in zip(tel.ids, stuck) if s)
        raise LoadStop(f"stopping: servo {names} held its torque limit for {policy.stall_s} s (a blocked joint): free it and check the gait")
    return since
