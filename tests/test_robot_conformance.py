"""One conformance suite, run over every ``Robot`` implementation in ``tests/robots.py``.

What a trial relies on: joint readings in SI units and joint order, targets
clamped to the limits whatever the caller sends, torque off on every exit, a
sensible gait walking forward and a zero-stride gait staying put.
"""

from __future__ import annotations

import numpy as np
import pytest
from robots import DETERMINISTIC, FACTORIES, REAL_TIME, RobotUnderTest

from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome, zero_stride_genome
from hilgait.morphology import AX18_TICK_RAD, MORPHOLOGIES, morphology
from hilgait.robot.interface import Odometer, Robot
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig


def _open(request):
    factory, name = request.param
    under_test = FACTORIES[factory](morphology(name))
    request.addfinalizer(under_test.close)
    return under_test


def _params(factories) -> list:
    """Every factory on every morphology, except the real-time ones: those run on one morphology (``active``), as the
    in-process ``dynamixel-sim`` runs the same driver on all three and the pty adds only the transport."""
    return [
        pytest.param((f, m), marks=[pytest.mark.realtime] if f in REAL_TIME else [])
        for f in factories for m in MORPHOLOGIES if f not in REAL_TIME or m == "active"
    ]


@pytest.fixture(params=_params(FACTORIES), ids=lambda p: f"{p[0]}-{p[1]}")
def rut(request) -> RobotUnderTest:
    return _open(request)


@pytest.fixture(params=_params(DETERMINISTIC), ids=lambda p: f"{p[0]}-{p[1]}")
def deterministic_rut(request) -> RobotUnderTest:
    return _open(request)


def _start_pose(rut: RobotUnderTest, genome: np.ndarray) -> None:
    rut.start(joint_trajectory(genome, rut.robot.morphology, np.zeros(1)).q[0])


# A trial of 4 periods after 1 of warm-up: the pty rig walks in real time, and 4 periods show a gait walking forward
# (the default gait walks ~0.5 m a period on every factory) as well as 12 do.
TRIAL = TrialConfig(periods=4, warmup_periods=1)


def _walk(rut: RobotUnderTest, genome: np.ndarray):
    _start_pose(rut, genome)
    with rut.robot:
        return run_trial(rut.robot, rut.odometer, genome, TRIAL)


def test_implements_the_protocols(rut: RobotUnderTest) -> None:
    assert isinstance(rut.robot, Robot) and isinstance(rut.odometer, Odometer)


def test_reads_every_joint_in_si_units(rut: RobotUnderTest) -> None:
    morph = rut.robot.morphology
    pose = joint_trajectory(default_genome(morph), morph, np.zeros(1)).q[0]
    rut.start(pose)
    with rut.robot:
        rut.robot.write(pose)
        rut.robot.clock.sleep_until(rut.robot.clock.now() + 0.5)
        state = rut.robot.read()
    n = len(morph.joint_names)
    assert state.position.shape == state.velocity.shape == state.effort.shape == (n,)
    # Holding the start pose, each joint reads within a few ticks of its target, in radians.
    assert np.abs(state.position - pose).max() < 0.05
    assert np.abs(state.velocity).max() < 0.5


def test_targets_past_the_limits_are_clamped(rut: RobotUnderTest) -> None:
    morph = rut.robot.morphology
    lower, upper = np.asarray(morph.lower), np.asarray(morph.upper)
    pose = joint_trajectory(default_genome(morph), morph, np.zeros(1)).q[0]
    rut.start(pose)
    with rut.robot:
        t = rut.robot.clock.now()
        for k in range(100):  # a second of commands far outside the limits
            rut.robot.write(np.where(np.arange(len(pose)) % 2, upper + 1.0, lower - 1.0))
            rut.robot.clock.sleep_until(t + (k + 1) / 100)
        q = rut.robot.read().position
    assert (q >= lower - 2 * AX18_TICK_RAD).all() and (q <= upper + 2 * AX18_TICK_RAD).all()


def test_bad_targets_are_refused(rut: RobotUnderTest) -> None:
    n = len(rut.robot.morphology.joint_names)
    with rut.robot:
        for bad in (np.zeros(n + 1), np.full(n, np.nan)):
            with pytest.raises(ValueError):
                rut.robot.write(bad)


def test_torque_is_off_after_normal_exit_and_after_an_exception(rut: RobotUnderTest) -> None:
    with rut.robot:
        assert not rut.torque_off()
    assert rut.torque_off()
    with pytest.raises(RuntimeError):
        with rut.robot:
            raise RuntimeError("operator abort")
    assert rut.torque_off()


def test_default_gait_walks_forward(rut: RobotUnderTest) -> None:
    result = _walk(rut, default_genome(rut.robot.morphology))
    assert result.distance > 0.5  # metres of arc in 4 periods
    assert result.fitness > 0.0
    assert all(d > 0.0 for d in result.period_distance)


def test_zero_stride_gait_stays_put(rut: RobotUnderTest) -> None:
    result = _walk(rut, zero_stride_genome(rut.robot.morphology))
    assert abs(result.distance) < 0.03


def test_same_genome_same_result_bit_for_bit(deterministic_rut: RobotUnderTest) -> None:
    genome = default_genome(deterministic_rut.robot.morphology)
    assert _walk(deterministic_rut, genome) == _walk(deterministic_rut, genome)
