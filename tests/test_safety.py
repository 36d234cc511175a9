"""The safety policy's pure checks: clamping, heat, voltage, a stalled joint."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.robot.faults import LoadStop, ThermalStop, VoltageStop
from hilgait.robot.safety import SafetyPolicy, Telemetry, check_running, check_start, clamp_targets, cool_enough, needs_rest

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
    check_running(tel((69.0, 30.0, 30.0)), P, np.full(3, np.nan), 1.8)
    with pytest.raises(ThermalStop, match="stopping: servo 3 70 C"):
        check_running(tel((30.0, 30.0, 70.0)), P, np.full(3, np.nan), 1.8)


def test_voltage_window() -> None:
    with pytest.raises(VoltageStop, match="refusing to start.*10.4"):
        check_start(tel(volts=10.4), P)
    check_running(tel(volts=10.2), P, np.full(3, np.nan), 1.8)  # sag under load is allowed while running
    with pytest.raises(VoltageStop, match="9.9 V"):
        check_running(tel(volts=9.9), P, np.full(3, np.nan), 1.8)
    with pytest.raises(VoltageStop):
        check_start(tel(volts=13.1), P)


def test_load_watch_stops_a_stalled_joint_after_its_time() -> None:
    since = np.full(3, np.nan)
    since = check_running(tel(load=(0.0, 1.75, 0.0), t=10.0), P, since, 1.8)
    assert since[1] == 10.0 and np.isnan(since[0])
    since = check_running(tel(load=(0.0, -1.75, 0.0), t=11.0), P, since, 1.8)
    since2 = check_running(tel(load=(0.0, 0.5, 0.0), t=11.2), P, since, 1.8)  # released: the timer resets
    assert np.isnan(since2[1])
    with pytest.raises(LoadStop, match="servo 2"):
        check_running(tel(load=(0.0, 1.75, 0.0), t=11.6), P, since, 1.8)
