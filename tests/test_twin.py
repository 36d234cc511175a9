"""The PyBullet twin of the rig: deterministic, level, AX-18-like servos."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilgait.gait.genome import default_genome
from hilgait.morphology import AX18_TICK_RAD, MORPHOLOGIES, morphology
from hilgait.sim_twin.evaluate import TwinEvaluator
from hilgait.sim_twin.twin import TwinRobot, quantize_within, tick_limits
from hilgait.trial.plan import TrialConfig

SHORT = TrialConfig(periods=3, warmup_periods=1)


@pytest.mark.parametrize("name", MORPHOLOGIES)
def test_fresh_twins_give_bit_identical_results(name: str) -> None:
    genome = default_genome(morphology(name))
    a, b = TwinEvaluator(name, SHORT), TwinEvaluator(name, SHORT)
    try:
        first = a(genome)
        assert b(genome) == first
        a(np.clip(genome + 0.2, 0, 1))  # another genome in between changes nothing
        assert a(genome) == first
    finally:
        a.close()
        b.close()


def test_body_rides_level_while_walking() -> None:
    twin = TwinRobot(morphology("static"))
    try:
        from hilgait.gait.controller import joint_trajectory

        genome = default_genome(twin.morphology)
        times = np.arange(0, 600) / 100
        traj = joint_trajectory(genome, twin.morphology, times)
        twin.reset(traj.q[0])
        pitch = []
        with twin:
            for k, q in enumerate(traj.q):
                twin.write(q)
                twin.clock.sleep_until(times[k] + 0.01)
                pitch.append(twin.odometer.read().pitch)
        assert max(abs(p) for p in pitch) < math.radians(8)  # the beam pitches, the body never rolls
    finally:
        twin.close()


def test_goals_are_quantized_to_ticks_inside_the_limits() -> None:
    lower, upper = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    q = quantize_within(np.array([5.0, -1e300, 0.3]), *tick_limits(lower, upper))
    assert (q >= lower).all() and (q <= upper).all()
    assert q[0] == pytest.approx(1.0, abs=AX18_TICK_RAD) and q[1] == pytest.approx(-1.0, abs=AX18_TICK_RAD)
    ticks = q / AX18_TICK_RAD
    assert ticks == pytest.approx(np.round(ticks)) and abs(q[2] - 0.3) <= AX18_TICK_RAD / 2


def test_servo_speed_is_limited_like_an_ax18() -> None:
    twin = TwinRobot(morphology("nofoot"))
    try:
        with twin:
            twin.write(np.array([1.5, 0.0, 0.0, 0.0]))
            twin.clock.sleep_until(0.05)
            state = twin.read()
        assert state.velocity[0] <= 10.3  # rad/s: the AX-18's no-load speed
        assert state.position[0] < 1.5 * 0.6  # a 1.5 rad step takes longer than 50 ms
    finally:
        twin.close()


# A genome that, before the servos had their gearbox's reflected inertia, made the light
# feet chatter on the ground and spun the hub up to 12 rad/s (70 m in 12 s): kept as a regression case.
CHATTER_GENOME = [0.2702, 1.0, 0.1681, 0.3669, 0.3352, 0.8584, 0.5804, 0.8141, 0.2175]
MAX_FOOT_SPEED = 0.470 / 0.6  # m/s: the longest stride (Table 1) swept in the 0.6 s ground state


@pytest.mark.parametrize("name", MORPHOLOGIES)
def test_no_gait_walks_faster_than_its_feet_push(name: str) -> None:
    """Energy comes from the feet: extreme and random genomes stay under the kinematic speed bound."""
    morph = morphology(name)
    n = len(default_genome(morph))
    rng = np.random.default_rng(7)
    genomes = [rng.integers(0, 2, n).astype(float) for _ in range(6)] + [rng.random(n) for _ in range(6)]
    if name == "active":
        genomes.append(np.array(CHATTER_GENOME))
    evaluator = TwinEvaluator(name, TrialConfig(periods=6, warmup_periods=1))
    try:
        speeds = [evaluator(g).speed for g in genomes]
    finally:
        evaluator.close()
    assert max(speeds) < 1.1 * MAX_FOOT_SPEED, speeds
