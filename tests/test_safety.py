"""The safety policy's pure checks: clamping, heat, voltage, a blocked joint (synthetic telemetry sequences)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.robot.errors import LoadStop, ThermalStop, VoltageStop
from hilgait.robot.safety import (
    SafetyPolicy,
    StallWatch,
    Telemetry,
    blocked_joints,
    check_running,
    check_start,
    clamp_targets,
    cool_enough,
    needs_rest,
)

P = SafetyPolicy()
IDS = (1, 2, 3)


def tel(temps=(30.0, 30.0, 30.0), volts=12.0, load=(0.0, 0.0, 0.0), t=0.0) -> Telemetry:
    return Telemetry(t, IDS, np.array(temps), np.full(3, volts), np.array(load))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=3, max_size=3))
def test_clamp_keeps_any_target_inside(values) -> None:
    lo, hi = np.array([-1.0, 0.0, -0.5]), np.array([1.0, 2.0, 0.5])
    q = clamp_targets(np.array(values), lo, hi)
    assert (q >= lo).all() and (q <= hi).all()


def test_clamp_refuses_bad_shapes_and_nan() -> None:
    lo, hi = np.zeros(3), np.ones(3)
    for bad in (np.zeros(4), np.array([0.0, np.nan, 0.0]), np.array([np.inf, 0, 0])):
        with pytest.raises(ValueError, match="3 finite joint angles"):
            clamp_targets(bad, lo, hi)


def test_thermal_policy() -> None:
    check_start(tel(), P)
    with pytest.raises(ThermalStop, match="refusing to start: servo 2 61 C"):
        check_start(tel((30.0, 61.0, 30.0)), P)
    assert needs_rest(tel((56.0, 30.0, 30.0)), P) and not needs_rest(tel((55.0, 30.0, 30.0)), P)
    assert cool_enough(tel((50.0, 40.0, 30.0)), P) and not cool_enough(tel((51.0, 40.0, 30.0)), P)
    check_running(tel((69.0, 30.0, 30.0)), P, StallWatch.idle(3), 1.8)
    with pytest.raises(ThermalStop, match="stopping: servo 3 70 C"):
        check_running(tel((30.0, 30.0, 70.0)), P, StallWatch.idle(3), 1.8)


def test_voltage_window() -> None:
    with pytest.raises(VoltageStop, match="refusing to start.*10.4"):
        check_start(tel(volts=10.4), P)
    check_running(tel(volts=10.2), P, StallWatch.idle(3), 1.8)  # sag under load is allowed while running
    with pytest.raises(VoltageStop, match="9.9 V"):
        check_running(tel(volts=9.9), P, StallWatch.idle(3), 1.8)
    with pytest.raises(VoltageStop):
        check_start(tel(volts=13.1), P)


LIMIT = 1.8  # N m, the torque limit the watch compares the load with
AT_LIMIT = 0.96 * LIMIT


def servo(t: float, load: float, position: float, goal: float, sampled: float | None = None) -> Telemetry:
    """Servo 2 (index 1) read at ``sampled`` (default t); servos 1 and 3 idle at their goals."""
    s = t if sampled is None else sampled
    return Telemetry(
        t, IDS, np.full(3, 30.0), np.full(3, 12.0), np.array([0.0, load, 0.0]),
        np.array([s, s, s]), np.array([0.0, position, 0.0]), np.array([0.0, goal, 0.0]),
    )


def run(samples: list[Telemetry], policy: SafetyPolicy = P) -> tuple[StallWatch, list[bool]]:
    watch, hits = StallWatch.idle(3), []
    for tel in samples:
        watch, stuck = blocked_joints(watch, tel, policy, LIMIT)
        hits.append(bool(stuck[1]))
    return watch, hits


EVERY = 0.06  # s: six servos read round robin at 100 Hz


def test_a_blocked_joint_is_stopped_at_stall_s_of_its_own_readings() -> None:
    """At the limit, far from the goal (the goal even runs away), position constant but for a tick of noise."""
    ts = 10.0 + EVERY * np.arange(40)
    samples = [servo(t, (-1) ** k * AT_LIMIT, 0.50 + 0.005 * (k % 2), 0.80 + 0.01 * k) for k, t in enumerate(ts)]
    _, hits = run(samples)
    first = hits.index(True)
    assert ts[first] - ts[0] >= P.stall_s and ts[first] - ts[0] < P.stall_s + EVERY + 1e-9
    with pytest.raises(LoadStop, match="servo 2 held its torque limit for 1.5 s without moving"):
        watch = StallWatch.idle(3)
        for tel in samples:
            watch = check_running(tel, P, watch, LIMIT)


def test_a_joint_working_hard_is_not_blocked() -> None:
    """At the limit for seconds, but moving (the move-in, lifting the body) or closing on its goal (stance)."""
    ts = 10.0 + EVERY * np.arange(100)
    moving = [servo(t, AT_LIMIT, 0.3 + 0.5 * (t - 10.0), 1.5) for t in ts]  # 0.5 rad/s, slow but moving
    closing = [servo(t, AT_LIMIT, 0.5, 1.2 - 0.1 * (t - 10.0)) for t in ts]  # held still while its goal comes back
    creeping = [servo(t, AT_LIMIT, 0.5 + 0.025 * ((t - 10.0) // 1.0), 1.5) for t in ts]  # a step > 0.02 rad every 1 s
    near = [servo(t, LIMIT, 0.5, 0.5 + 0.8 * P.stall_error_rad) for t in ts]  # saturated, but at its goal
    for samples in (moving, closing, creeping, near):
        assert not any(run(samples)[1])


def test_stale_or_gapped_readings_make_no_stall() -> None:
    """The dry run's false alarm: one reading at the limit, 1.5 s without a new one (the move-in), the same
    stale value again; and two bursts at the limit separated by more than ``stall_gap_s``."""
    stale = [servo(10.0, AT_LIMIT, 0.5, 1.0), servo(11.6, AT_LIMIT, 0.5, 1.0, sampled=10.0), servo(12.0, AT_LIMIT, 0.5, 1.0, sampled=10.0)]
    watch, hits = run(stale)
    assert not any(hits) and watch.since[1] == 10.0 and watch.seen[1] == 10.0
    burst = [servo(t, AT_LIMIT, 0.5, 1.0) for t in 10.0 + EVERY * np.arange(12)]
    later = [servo(t, AT_LIMIT, 0.5, 1.0) for t in 10.66 + P.stall_gap_s + 0.01 + EVERY * np.arange(12)]
    assert not any(run(burst + later)[1])
    never = Telemetry(10.0, IDS, np.full(3, 30.0), np.full(3, 12.0), np.full(3, LIMIT))  # no positions: no evidence
    assert not blocked_joints(StallWatch.idle(3), never, P, LIMIT)[1].any()


def test_released_joint_resets_its_stall() -> None:
    ts = 10.0 + EVERY * np.arange(60)
    samples = [servo(t, 0.3 if k == 15 else AT_LIMIT, 0.5, 1.0) for k, t in enumerate(ts)]
    _, hits = run(samples)
    assert ts[hits.index(True)] - ts[16] >= P.stall_s  # counted again from the first reading back at the limit


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(0.01, 0.7), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)), min_size=2, max_size=40))
def test_progress_within_stall_s_never_stops(steps) -> None:
    """Any walk at the limit that moves, or closes on its goal, by more than stall_move_rad at least every 0.7 s is never blocked."""
    t, q, goal, samples = 10.0, 0.0, 1.0, []
    for dt, dq, dg in steps:
        t += dt
        if not (abs(dq) > P.stall_move_rad or abs(goal + dg - q - dq) < abs(goal - q) - P.stall_move_rad):
            dq = 2 * P.stall_move_rad + 1e-6  # force progress every step
        q, goal = q + dq, goal + dg
        for k in range(int(dt // EVERY)):
            samples.append(servo(t - dt + k * EVERY, AT_LIMIT, q - dq, goal - dg))
        samples.append(servo(t, AT_LIMIT, q, goal))
    assert not any(run(samples)[1])
