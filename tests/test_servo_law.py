"""The ``ax18`` law's gear friction (issue 19): none by default, the twin as it was; a drive torque below it moves nothing."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hilgait.gait.genome import genome_length
from hilgait.morphology import AX18_TICK_RAD, morphology
from hilgait.sim_twin.evaluate import TwinEvaluator
from hilgait.sim_twin.fit.spec import check_params, fit_range
from hilgait.sim_twin.physics import TwinPhysics, load_physics, physics_from_setting, physics_setting, save_physics
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.identify import BENCH_PARAMS

# An ax18 twin off its defaults; walked by the law before it had gear friction (commit 73a07e6, the same machine):
# morphology -> (fitness, distance) as float.hex, genome default_rng(11).random(n), 1 warm-up + 3 scored periods.
LAW = TwinPhysics(servo="ax18").with_values(**{"ax18.backlash_deg": 1.0, "ax18.latency_s": 0.006, "ax18.compliance_slope_ticks": 48.0})
BEFORE = {"active": ("0x1.cafade3176712p+6", "0x1.2c18d0d492050p+0"), "static": ("0x1.0ed6d2ba8a97dp+7", "0x1.6042f709415cbp+0")}
REL = 1e-9  # last-bit noise between CPUs (tests/test_twin_physics.py measured it); gear friction of 0.01 N m moves these by > 1e-4
NOFOOT = morphology("nofoot")
KNEE = 1  # nofoot's left knee: lifted, the shank hangs at 0, so the knee's only load is the servo's own push


def _walk(name: str, physics: TwinPhysics) -> tuple[float, float]:
    ev = TwinEvaluator(name, TrialConfig(periods=3, warmup_periods=1), physics=physics)
    r = ev(np.random.default_rng(11).random(genome_length(morphology(name))))
    ev.close()
    return r.fitness, r.distance


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_a_friction_free_ax18_law_walks_as_the_law_did_before_it_had_friction(name: str) -> None:
    before = tuple(float.fromhex(v) for v in BEFORE[name])
    assert _walk(name, LAW) == pytest.approx(before, rel=REL)
    assert _walk(name, LAW.with_values(**{"ax18.gear_coulomb_nm": 0.01})) != pytest.approx(before, rel=1e-6)  # the key acts


def _knee_step(friction: float, limit: float) -> float:
    """Degrees the lifted knee moves in 1 s towards a goal 0.3 rad away, under this torque limit and gear friction."""
    tw = TwinRobot(NOFOOT, TwinPhysics(servo="ax18").with_values(**{"ax18.gear_coulomb_nm": friction}), lifted=True)
    n = len(NOFOOT.joint_names)
    tw.command(np.zeros(n), enabled=True, torque_limit=limit)
    tw.step_until(0.5)
    start = tw.joint_state().position[KNEE]
    goal = np.zeros(n)
    goal[KNEE] = 0.3
    tw.command(goal, enabled=True, torque_limit=limit)
    tw.step_until(1.5)
    moved = math.degrees(tw.joint_state().position[KNEE] - start)
    tw.close()
    return moved


def test_gear_friction_stops_a_motion_whose_drive_torque_is_below_it() -> None:
    assert _knee_step(0.0, 0.05) > 10.0  # frictionless, a 0.05 N m push moves the free shank most of the way
    assert abs(_knee_step(0.1, 0.05)) < math.degrees(AX18_TICK_RAD)  # the gear holds against a push below its friction
    assert _knee_step(0.1, 0.3) > 5.0  # ... and yields to one above it


def test_gear_friction_holds_a_limp_leg_its_load_is_below() -> None:
    held = np.array([math.pi / 2, 0.0, math.pi / 2, 0.0])  # both legs out forward: the hips carry the legs' weight
    for friction, falls in ((0.0, True), (1.0, False)):
        tw = TwinRobot(NOFOOT, TwinPhysics(servo="ax18").with_values(**{"ax18.gear_coulomb_nm": friction}))
        tw.reset(held)
        tw.command(held, enabled=np.array([True, True, False, False]))
        tw.step_until(1.0)
        assert bool(tw.joint_state().position[2] < held[2] - 0.2) is falls  # the limp hip: only the gear's friction holds it
        assert tw.read().effort[2] == 0.0  # torque off: no drive torque, friction is not load
        tw.close()


def test_a_twin_file_without_friction_reads_and_writes_as_before(tmp_path: Path) -> None:
    old = tmp_path / "old.toml"  # a twin file written before the key existed
    save_physics(LAW, old)
    text = old.read_text()
    assert "gear_coulomb_nm" not in text and "gear_coulomb_nm" not in str(physics_setting(LAW))  # sessions store what they did
    assert load_physics(old) == LAW and load_physics(old).ax18.gear_coulomb_nm == 0.0
    spelled = tmp_path / "spelled.toml"
    spelled.write_text(text.replace("[ax18]\n", "[ax18]\ngear_coulomb_nm = 0.0\n"))
    assert load_physics(spelled) == LAW
    rough = LAW.with_values(**{"ax18.gear_coulomb_nm": 0.04})
    save_physics(rough, tmp_path / "rough.toml")
    assert tomllib.loads((tmp_path / "rough.toml").read_text())["ax18"]["gear_coulomb_nm"] == 0.04
    assert physics_from_setting(physics_setting(rough)) == rough
    (tmp_path / "bad.toml").write_text(text.replace("[ax18]\n", "[ax18]\ngear_coulomb_nm = -0.1\n"))
    with pytest.raises(Exception, match=r"\[ax18\]\.gear_coulomb_nm: -0.1 is outside"):
        load_physics(tmp_path / "bad.toml")


def test_gear_friction_is_a_bench_parameter_and_fittable_by_name() -> None:
    assert "ax18.gear_coulomb_nm" in BENCH_PARAMS
    assert check_params(("ax18.gear_coulomb_nm",), "ax18") == ("ax18.gear_coulomb_nm",)
    assert fit_range("ax18.gear_coulomb_nm") == (0.0, 0.3, False)
