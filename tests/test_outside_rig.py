"""The outside rig (MuJoCo, ``hilgait.sim_twin.outside``): it walks, it repeats itself for a seed, its servo is not the twin's,
torque off is limp, its files are checked like twin files, and a dry run through the real driver walks on it."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hilgait.errors import UserError
from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.sim_twin.evaluate import RealityEvaluator
from hilgait.sim_twin.outside.robot import OutsideRobot
from hilgait.sim_twin.outside.spec import OutsidePhysics, load_outside, outside_setting
from hilgait.sim_twin.physics import AX18Servo, PhysicsError, TwinPhysics
from hilgait.sim_twin.reality import load_reality, reality_from_setting
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.physics_files import REALITY
from hilgait.trials.app.session import SessionSpec, launch
from hilgait.trials.session.journal import Journal

REALITY_FILES = Path(__file__).resolve().parents[1] / "examples" / "reality"
OUTSIDE = REALITY_FILES / "outside.toml"


@pytest.fixture(scope="module")
def rig1() -> OutsidePhysics:
    p = load_reality(OUTSIDE)
    assert isinstance(p, OutsidePhysics)
    return p


@pytest.mark.parametrize("name", ["nofoot", "static", "active"])
def test_the_default_gait_walks_forward_at_a_plausible_speed(rig1: OutsidePhysics, name: str) -> None:
    ev = RealityEvaluator(name, TrialConfig(), rig1)  # the rig's trial: 2 warm-up + 12 scored periods
    try:
        result = ev(default_genome(morphology(name)))
    finally:
        ev.close()
    assert 0.05 < result.speed < 1.0, result.speed
    assert sum(d > 0 for d in result.period_distance) >= 10


def test_a_trial_is_the_same_for_its_number_and_differs_for_another(rig1: OutsidePhysics) -> None:
    genome = default_genome(morphology("active"))
    runs = []
    for _ in range(2):
        ev = RealityEvaluator("active", TrialConfig(periods=2, warmup_periods=1), rig1)
        runs.append([ev(genome, trial=k).period_distance for k in (3, 4)])
        ev.close()
    assert runs[0] == runs[1]  # same run, same machine: bit for bit
    assert runs[0][0] != runs[0][1]  # trial 4 drew other friction, battery, heat and noise


def test_its_files_are_checked_like_twin_files(tmp_path: Path, rig1: OutsidePhysics) -> None:
    assert load_outside(REALITY_FILES / "outside-worn.toml") != rig1
    assert reality_from_setting(outside_setting(rig1), "journal") == rig1  # what a dry run's journal stores reads back
    assert isinstance(load_reality(REALITY_FILES / "soft.toml"), TwinPhysics)  # a twin physics stays one
    text = OUTSIDE.read_text()
    for bad, named in (
        (text.replace("[servo]", "[servo]\nslope = 3"), "[servo]: unknown key 'slope'"),
        (text.replace("backlash_deg = 0.7", "backlash_deg = -1"), "[servo].backlash_deg: -1.0 is outside"),
        (text.replace("[hub]", "[hubs]"), "unknown key 'hubs'"),
        (text.replace('engine = "mujoco"', 'engine = "bullet"'), "engine must be 'mujoco'"),
        (text.replace("seed = 7", "seed = 7.5"), "[variation].seed: must be a whole number"),
    ):
        path = tmp_path / "rig.toml"
        path.write_text(bad)
        with pytest.raises(PhysicsError, match=named.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")) as err:
            load_reality(path)
        assert str(path) in err.value.message
    with pytest.raises(UserError, match="cannot read it"):
        load_reality(tmp_path / "missing.toml")


def _hold_legs_forward(robot: OutsideRobot | TwinRobot, limit_nm: float, seconds: float = 1.5) -> np.ndarray:
    """The nofoot legs straight out forward (hip +90 deg, knee 0), feet in the air, beam on its stop: the horns' steady error, rad."""
    goal = np.array([math.pi / 2, 0.0, math.pi / 2, 0.0])
    robot.reset(goal)
    robot.command(goal, enabled=True, torque_limit=limit_nm)
    robot.step_until(seconds)
    return goal - robot.joint_state().position


def test_the_servo_is_a_p_controller_not_the_twins_compliance_law(rig1: OutsidePhysics) -> None:
    """A P controller's steady error does not depend on the torque limit (the current cap) while the load is under it; the twin's
    ax18 law ramps torque *to the limit* over its slope, so its error grows as the limit falls."""
    quiet = replace(rig1, noise=replace(rig1.noise, position_ticks=0.0))
    outside = OutsideRobot(morphology("nofoot"), quiet)
    e_high, e_low = _hold_legs_forward(outside, 1.8)[0], _hold_legs_forward(outside, 0.9)[0]
    load = abs(outside.joint_state().effort[0])
    s = quiet.servo
    # e = deadband + load / stall x full duty; the gear's dry friction may carry up to coulomb of the load; the pot reads ticks
    lo = math.radians(s.deadband_deg) + max(load - s.coulomb_nm, 0.0) / s.stall_torque_nm * math.radians(s.full_duty_error_deg)
    hi = math.radians(s.deadband_deg) + load / s.stall_torque_nm * math.radians(s.full_duty_error_deg)
    tick = math.radians(300 / 1024)
    assert 0.2 < load < s.current_limit_nm * 0.9 / 1.8  # gravity on the leg, under the lower cap
    assert lo - tick <= e_high <= hi + tick and lo - tick <= e_low <= hi + tick
    assert abs(e_low - e_high) < tick
    twin = TwinRobot(morphology("nofoot"), TwinPhysics(servo="ax18", ax18=AX18Servo()))
    try:
        t_high, t_low = _hold_legs_forward(twin, 1.8)[0], _hold_legs_forward(twin, 0.9)[0]
    finally:
        twin.close()
    assert t_low > 1.6 * t_high  # the twin's law: error ~ load / limit x slope


def test_the_gears_play_takes_the_side_of_the_load_and_keeps_it(rig1: OutsidePhysics) -> None:
    """The rotor sits half the backlash behind the horn on the loaded flank; when the load reverses the horn crosses the gap:
    the play is state (the twin's backlash is a dead band in the error, with no rotor)."""
    quiet = replace(rig1, noise=replace(rig1.noise, position_ticks=0.0))
    robot = OutsideRobot(morphology("nofoot"), quiet)
    half = math.radians(quiet.servo.backlash_deg) / 2
    plays = []
    for hip in (math.radians(80), math.radians(-80)):  # feet in the air: gravity pulls the leg back, then forward
        goal = np.array([hip, 0.0, hip, 0.0])
        robot.reset(goal)
        robot.command(goal, enabled=True)
        robot.step_until(1.0)
        plays.append(robot.joint_state().position[0] - robot.rotor_angles()[0])
    forward, backward = plays
    assert forward == pytest.approx(-half, abs=0.15 * half) and backward == pytest.approx(half, abs=0.15 * half)


def test_torque_off_is_limp(rig1: OutsidePhysics) -> None:
    morph = morphology("static")
    robot = OutsideRobot(morph, rig1)
    robot.reset(joint_trajectory(default_genome(morph), morph, np.zeros(1)).q[0])  # the gait's start pose: feet on the floor
    with robot:
        robot.step_until(1.0)
        held = robot.hub_angles()[1]
    assert not robot.torque_enabled
    robot.step_until(2.0)
    dropped = robot.hub_angles()[1]
    assert abs(held) < 0.05  # standing, the beam about level
    assert dropped > held + 0.1  # limp: the legs fold, the body sinks towards the pitch stop (positive pitch: the far end down)
    assert not np.abs(robot.read().effort).any()


@pytest.mark.slow  # a whole dry run on simulated time: ~6 s of CPU
def test_a_dry_run_through_the_real_driver_walks_on_the_outside_rig(tmp_path: Path, rig1: OutsidePhysics) -> None:
    out = tmp_path / "s"
    given = {"optimizer": "random", "pop": 2, "gens": 1, "periods": 2, "warmup_periods": 1, "rewalk": 0, "reference_every": 0}
    assert launch(SessionSpec.dry_run(None, given, "", out, reality=OUTSIDE), live=False) == 0
    with Journal.open(out) as journal:
        assert journal.count_trials() == (2, 0)
        assert reality_from_setting(journal.meta(REALITY), "journal") == rig1  # a resume faces the same rig
        assert all(r["distance"] > 0.05 for r in journal.trial_rows())
