"""``twin fit --ensemble K --calibrate``: the members widened until the held-out speeds fall inside their range at the
nominal rate (fit/spread.py), and its refusals."""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.fit import FitError, FitSpec, LoggedReality
from hilgait.sim_twin.fit.spread import calibrate, coverage, inflate, nominal_coverage, unit_coordinates, widened
from hilgait.sim_twin.physics import TwinPhysics, load_physics
from hilgait.trial.bench import bench_design
from hilgait.trial.log import save_npz
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.servo_bench import QUICK, simulated_bench

PARAMS = ("contact.ground_friction", "hub.yaw_coulomb_nm")
FIT = TwinPhysics().with_values(**{"contact.ground_friction": 0.6, "hub.yaw_coulomb_nm": 0.1})
# a bootstrap's members: close to the fit, on both sides of it in friction
MEMBERS = [FIT, FIT.with_values(**{"contact.ground_friction": 0.66}), FIT.with_values(**{"contact.ground_friction": 0.55, "hub.yaw_coulomb_nm": 0.11})]


def _speeds(twins: Sequence[TwinPhysics]) -> np.ndarray:
    """A stand-in for the held-out replays: 8 gaits whose speed rises with the ground friction, each at its own rate."""
    rate = np.linspace(0.2, 1.0, 8)
    return np.array([0.3 + rate * (t.contact.ground_friction - 0.6) - 0.5 * (t.hub.yaw_coulomb_nm - 0.1) for t in twins])


def test_the_nominal_coverage_and_the_widening_keep_the_fit_and_the_box() -> None:
    assert nominal_coverage(5) == pytest.approx(4 / 6) and nominal_coverage(2) == pytest.approx(1 / 3)
    x = unit_coordinates(MEMBERS, PARAMS)
    assert np.array_equal(inflate(x, 1.0), x)
    far = inflate(x, 50.0)
    assert np.array_equal(far[0], x[0]) and far.min() >= 0.0 and far.max() <= 1.0 and np.ptp(far[:, 0]) > np.ptp(x[:, 0])
    twins = widened(MEMBERS, PARAMS, 3.0)
    assert twins[0] is MEMBERS[0] and len(twins) == 3
    assert twins[1].contact.ground_friction > 0.66 and twins[2].contact.ground_friction < 0.55  # three times as far from the fit
    assert twins[1].masses == FIT.masses and twins[1].servo == FIT.servo  # what was not fitted is the fit's


def test_calibration_widens_until_the_held_out_speeds_fall_inside_at_the_nominal_rate() -> None:
    predicted = _speeds(MEMBERS)
    offsets = np.array([0.0, 0.02, -0.02, 0.04, -0.04, 0.06, -0.06, 0.05])  # the rig's speeds scatter around the fit's
    measured = predicted[0] + offsets
    before = coverage(predicted, measured)
    kept, after, record = calibrate(MEMBERS, PARAMS, predicted, measured, _speeds)
    assert before < nominal_coverage(3) <= coverage(after, measured) == pytest.approx(record["inside_range_tried"][-1])
    assert record["inside_range_before"] == before and record["reached"] and record["scale"] > 1.0
    assert record["scales_tried"][0] == 1.0 and record["scale"] == record["scales_tried"][-1]  # the first scale that reaches it
    assert np.allclose(after, _speeds(kept)) and kept[0] is MEMBERS[0] and len(kept) == 3
    again = calibrate(MEMBERS, PARAMS, predicted, measured, _speeds)
    assert again[2] == record and [t.to_dict() for t in again[0]] == [t.to_dict() for t in kept]  # deterministic
    # already covered: the bootstrap's own members are kept, nothing is replayed
    none, same, rec = calibrate(MEMBERS, PARAMS, predicted, predicted[0], lambda t: pytest.fail("replayed"))
    assert none == MEMBERS and same is predicted and rec["scale"] == 1.0 and rec["scales_tried"] == [1.0]


def test_calibration_that_cannot_reach_the_target_keeps_its_best_scale_and_says_so() -> None:
    predicted = _speeds(MEMBERS)
    measured = predicted[0] + 5.0  # every twin far below the rig: no widening reaches it
    kept, _, record = calibrate(MEMBERS, PARAMS, predicted, measured, _speeds)
    assert not record["reached"] and record["scale"] == 1.0 and kept == MEMBERS and len(record["scales_tried"]) == 7


def test_calibrate_without_an_ensemble_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(FitError, match="--calibrate widens an ensemble's spread, and --ensemble is 0"):
        FitSpec(ensemble=0, calibrate=True)
    out = tmp_path / "twin.toml"
    assert main(["twin", "fit", str(tmp_path), "--out", str(out), "--ensemble", "0", "--calibrate"]) == 2
    err = capsys.readouterr().err
    assert "--calibrate widens an ensemble's spread" in err and "give --ensemble K >= 2" in err and not out.exists()


@pytest.mark.slow  # a bench and walks recorded, two short fits: ~10 s of CPU
def test_calibrate_is_refused_on_bench_logs_alone_and_widens_the_walking_stage_of_a_staged_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    nofoot = morphology("nofoot")
    late = TwinPhysics(servo="ax18").with_values(**{"ax18.latency_s": 0.02, "contact.ground_friction": 0.4})
    bench = tmp_path / "bench"
    bench.mkdir()
    for i, r in enumerate(simulated_bench(nofoot, late, bench_design(nofoot, QUICK["amplitudes_deg"], QUICK["speeds_rad_s"], QUICK["torque_fractions"]))):
        save_npz(r, bench / f"bench-{i:03d}.npz")
    walk = tmp_path / "walk"
    rig = LoggedReality("nofoot", TrialConfig(periods=2, warmup_periods=1), late)
    try:
        for i, g in enumerate(latin_hypercube(10, genome_length(nofoot), np.random.default_rng(4))):
            save_npz(rig.walk(g).log, walk / f"trial-{i}.npz")  # type: ignore[arg-type]
    finally:
        rig.close()
    out = tmp_path / "twin.toml"
    args = ["--out", str(out), "--evaluations", "4", "--workers", "1", "--quiet", "--force", "--calibrate", "--ensemble", "2"]
    assert main(["twin", "fit", str(bench), *args, "--params", "ax18.latency_s"]) == 2
    err = capsys.readouterr().err
    assert "--calibrate: bench logs walk no gait" in err and "twin fit BENCH WALK --calibrate" in err and not out.exists()
    assert main(["twin", "fit", str(bench), str(walk), *args, "--params", "ax18.latency_s,contact.ground_friction"]) == 0
    printed = capsys.readouterr().out
    assert "stage 2 of 2" in printed and "--calibrate: the members' offsets from the fit widened x" in printed
    twin = load_physics(out)
    assert len(twin.ensemble) == 2 and {m.ax18.latency_s for m in twin.ensemble} == {twin.ax18.latency_s}  # the bench's servo, fixed
    assert "calibration" in tomllib.loads(out.read_text())["fit"]["ensemble"]


@pytest.mark.slow  # two fits of 4 evaluations (what is tested is the widening, not the fit): ~8 s of CPU
def test_twin_fit_calibrate_writes_a_widened_ensemble_deterministically(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    reality = TwinPhysics().with_values(**{"contact.ground_friction": 0.35, "hub.yaw_coulomb_nm": 0.15, "masses.body_scale": 1.3})
    genomes = latin_hypercube(16, genome_length(morphology("nofoot")), np.random.default_rng(2))
    rig = LoggedReality("nofoot", TrialConfig(periods=2, warmup_periods=1), reality)
    try:
        for i, g in enumerate(genomes):
            save_npz(rig.walk(g).log, tmp_path / "logs" / f"trial-{i + 1}.npz")  # type: ignore[arg-type]
    finally:
        rig.close()
    argv = ["twin", "fit", str(tmp_path / "logs"), "--params", ",".join(PARAMS), "--servo", "stiff", "--evaluations", "4", "--periods", "1",
            "--workers", "1", "--quiet", "--force", "--ensemble", "3", "--calibrate", "--seed", "2"]
    assert main([*argv, "--out", str(tmp_path / "a.toml")]) == 0
    printed = capsys.readouterr().out
    assert "--calibrate: the members' offsets from the fit widened x" in printed and "target 50%" in printed
    twin = load_physics(tmp_path / "a.toml")
    assert len(twin.ensemble) == 3 and twin.ensemble[0] == twin.centre().with_values(fit={"member": 1})  # member 1 is still the fit
    table = tomllib.loads((tmp_path / "a.toml").read_text())["fit"]["ensemble"]
    cal = table["calibration"]
    assert cal["target_inside_range"] == 0.5 and cal["scales_tried"][0] == 1.0 and table["inside_range"] >= cal["inside_range_before"]
    assert table["inside_range"] == max(cal["inside_range_tried"]) and "widened on the held-out gaits" in table["how"]
    assert main([*argv, "--out", str(tmp_path / "b.toml")]) == 0
    b = load_physics(tmp_path / "b.toml")
    assert [m.to_dict() for m in b.ensemble] == [m.to_dict() for m in twin.ensemble]  # the same logs and seed: the same members
