"""A twin you are unsure of: ensemble files, evolving on every member, the ensemble prior, and their refusals."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.gait.genome import default_genome, genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import Prior
from hilgait.optimizer.bo import BayesOpt
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.evaluate import TwinEvaluator
from hilgait.sim_twin.fit import LoggedReality
from hilgait.sim_twin.physics import (
    PhysicsError,
    TwinPhysics,
    ensemble_fitness,
    load_physics,
    parse_physics,
    physics_from_setting,
    physics_setting,
    save_physics,
)
from hilgait.trial.log import save_npz
from hilgait.trial.plan import TrialConfig
from hilgait.trials.evaluation.twin import PoolEvaluator, SerialEvaluator
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import PRIOR

TINY = TrialConfig(periods=1, warmup_periods=0)
SLIPPERY = TwinPhysics().with_values(**{"contact.ground_friction": 0.35, "hub.yaw_coulomb_nm": 0.15})
PAIR = TwinPhysics(ensemble=(TwinPhysics(), SLIPPERY))
WALK = ["--periods", "1", "--warmup", "0", "--workers", "1"]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_an_ensemble_file_round_trips_and_a_single_twin_file_is_as_before(tmp_path: Path) -> None:
    save_physics(PAIR, tmp_path / "pair.toml")
    doc = tomllib.loads((tmp_path / "pair.toml").read_text())
    assert len(doc["ensemble"]) == 2 and doc["ensemble_statistic"] == "mean-std" and doc["ensemble"][1]["contact"]["ground_friction"] == 0.35
    back = load_physics(tmp_path / "pair.toml")
    assert back == PAIR and back.members() == (TwinPhysics(), SLIPPERY) and back.centre() == TwinPhysics()
    assert physics_from_setting(physics_setting(PAIR)) == PAIR  # as a session stores it
    save_physics(SLIPPERY, tmp_path / "one.toml")
    one = tomllib.loads((tmp_path / "one.toml").read_text())
    assert not {"ensemble", "ensemble_statistic", "randomize"} & set(one) and load_physics(tmp_path / "one.toml").members() == (SLIPPERY,)


def test_the_statistics_of_the_members_fitnesses() -> None:
    f = np.array([1.0, 2.0, 3.0, 6.0])
    assert ensemble_fitness(f, "mean") == 3.0
    assert ensemble_fitness(f, "mean-std") == pytest.approx(3.0 - f.std())
    assert ensemble_fitness(f, "mean-2std") == pytest.approx(3.0 - 2 * f.std())
    assert ensemble_fitness(f, "q25") == pytest.approx(np.quantile(f, 0.25))


@pytest.mark.parametrize(("text", "message"), [
    ('[[ensemble]]\n[ensemble.contact]\nground_friction = 0.5\n', "[[ensemble]] has 1 member: an ensemble needs K >= 2"),
    ('[[ensemble]]\n[[ensemble]]\n[ensemble.contact]\nground_friction = 50.0\n', "[[ensemble]] member 2: [contact].ground_friction: 50.0 is outside"),
    ('[[ensemble]]\n[[ensemble]]\n[ensemble.masses]\nbody_scal = 1.0\n', "[[ensemble]] member 2: [masses]: unknown key 'body_scal'"),
    ('ensemble_statistic = "median"\n[[ensemble]]\n[[ensemble]]\n', "'median' is not a statistic of the members' fitnesses"),
    ('ensemble_statistic = "mean"\n', "ensemble_statistic without [[ensemble]] members"),
    ('[randomize]\nmembers = 1\n', "[randomize].members: 1: an ensemble needs K >= 2 members"),
    ('[randomize]\nmember = 4\n', "[randomize]: unknown key 'member'"),
])
def test_an_ensemble_that_is_not_one_is_refused_in_one_line_naming_the_member(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str,
) -> None:
    bad = _write(tmp_path / "bad.toml", text)
    with pytest.raises(PhysicsError) as exc:
        load_physics(bad)
    assert message in exc.value.message and str(bad) in exc.value.message
    out = tmp_path / "session"
    assert main(["evolve", "--robot", "twin", "--morphology", "nofoot", "--pop", "4", "--gens", "1", "--twin", str(bad), *WALK, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and not out.exists()


def test_domain_randomization_draws_a_seeded_ensemble_around_the_file_s_twin(tmp_path: Path) -> None:
    dr = parse_physics({"randomize": {"members": 4, "seed": 3}}, "dr")
    again = parse_physics({"randomize": {"members": 4, "seed": 3}}, "dr")
    assert len(dr.ensemble) == 4 and dr == again and dr.ensemble[0] == TwinPhysics()  # the file's own twin is member 1
    frictions = [m.contact.ground_friction for m in dr.ensemble]
    assert len(set(frictions)) == 4 and all(0.01 <= f <= 5 for f in frictions)
    assert [m.hub.yaw_viscous_nm_s for m in dr.ensemble] == [0.0] * 4  # a constant at 0 stays 0
    other = parse_physics({"randomize": {"members": 4, "seed": 4}}, "dr")
    assert other.ensemble[1] != dr.ensemble[1]
    narrow = parse_physics({"randomize": {"members": 4, "seed": 3, "scale": 0.0}}, "dr")
    assert all(m == TwinPhysics() for m in narrow.ensemble)
    save_physics(dr, tmp_path / "dr.toml")  # written out, it is the ensemble it drew (and says how)
    assert load_physics(tmp_path / "dr.toml") == dr and tomllib.loads((tmp_path / "dr.toml").read_text())["randomize"]["seed"] == 3


def test_a_genome_walks_on_every_member_and_its_fitness_is_the_statistic() -> None:
    genome = default_genome(morphology("nofoot"))
    ens, one, two = (TwinEvaluator("nofoot", TINY, physics=p) for p in (PAIR, TwinPhysics(), SLIPPERY))
    try:
        result, extra = ens.walk(genome)
        a, b = one(genome), two(genome)
    finally:
        for e in (ens, one, two):
            e.close()
    assert extra["ensemble_fitness"] == [a.fitness, b.fitness] and extra["ensemble_speed"] == [a.speed, b.speed]  # same run, same machine
    assert extra["ensemble_statistic"] == "mean-std" and a.fitness != b.fitness
    assert result.fitness == pytest.approx(np.mean([a.fitness, b.fitness]) - np.std([a.fitness, b.fitness]), rel=1e-12)
    assert result.speed == pytest.approx((a.speed + b.speed) / 2, rel=1e-12)


def test_evolve_on_an_ensemble_journals_every_member_and_play_walks_its_own_twin(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    twin = tmp_path / "pair.toml"
    save_physics(PAIR.with_values(ensemble_statistic="mean"), twin)
    out = tmp_path / "session"
    argv = ["evolve", "--robot", "twin", "--morphology", "nofoot", "--pop", "4", "--gens", "1", "--twin", str(twin), *WALK, "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        rows = journal.trial_rows()
    assert len(rows) == 4
    for r in rows:
        members = r["extra"]["ensemble_fitness"]
        assert len(members) == 2 and r["fitness"] == pytest.approx(np.mean(members), rel=1e-12)
    capsys.readouterr()
    assert main(["play", "--morphology", "nofoot", "--twin", str(twin), "--periods", "1", "--warmup", "0"]) == 0
    assert f"--twin {twin}: an ensemble of 2; this walks its own twin" in capsys.readouterr().out


def _fitted_ensemble(path: Path, morph: str) -> Path:
    fitted = {"morphology": morph, "params": {"contact.ground_friction": 0.9, "masses.body_scale": 1.0}}
    save_physics(TwinPhysics(fit=fitted, ensemble=(TwinPhysics(), SLIPPERY)), path)
    return path


def test_study_takes_one_ensemble_per_morphology_and_refuses_another_morphology_s(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    active, static = _fitted_ensemble(tmp_path / "active.toml", "active"), _fitted_ensemble(tmp_path / "static.toml", "static")
    study = ["study", "--pop", "4", "--gens", "1", "--seeds", "1", "--workers", "1", "--morphologies", "active", "static"]
    out = tmp_path / "swapped"
    assert main([*study, "--twin", f"active={static}", f"static={active}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--twin {static} was fitted on the static robot, not the active one" in err and not out.exists()
    for given, message in (
        ([f"active={active}"], "--twin: no twin for static"),
        ([f"active={active}", f"active={static}"], "active is given twice"),
        ([f"nofoot={active}", f"static={static}"], "'nofoot' is not one of the studied morphologies"),
    ):
        assert main([*study, "--twin", *given, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err and not out.exists()


def test_twin_fit_refuses_an_ensemble_of_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "twin.toml"
    assert main(["twin", "fit", str(tmp_path), "--out", str(out), "--ensemble", "1"]) == 2
    err = capsys.readouterr().err
    assert "--ensemble 1: an ensemble needs K >= 2 members" in err and "--ensemble 0 for one twin" in err and not out.exists()


def _prior(std: np.ndarray | None) -> Prior:
    rng = np.random.default_rng(5)
    g = rng.random((60, 2))
    return Prior(g, np.sin(3 * g[:, 0]) + g[:, 1], "test", std)


def _run(prior: Prior, gens: int = 4) -> BayesOpt:
    bo = BayesOpt(2, np.random.default_rng(1), pop=2, generations=gens, prior=prior, candidates=50, local=20)
    for _ in range(gens):
        x = bo.ask()
        bo.tell(x, np.cos(2 * x[:, 0]) + 0.5 * x[:, 1])
    return bo


def test_an_ensemble_prior_s_spread_widens_the_gp_where_the_members_disagree_and_resumes_exactly() -> None:
    flat = _prior(None)
    std = np.where(flat.genomes[:, 0] > 0.5, 1.0, 0.0)  # the members disagree on one half of the cube only
    ens = _run(_prior(std))
    one = _run(flat)
    assert ens.prior is not None and ens.prior.digest != flat.digest
    probe = np.array([[0.9, 0.5], [0.1, 0.5]])
    _, sd_ens = ens.predict(probe)
    _, sd_one = one.predict(probe)
    assert sd_ens[0] > sd_one[0] * 1.05  # wider where they disagree
    restored = BayesOpt.from_state(ens.state())
    assert np.array_equal(restored.ask(), ens.ask()) and restored.prior is not None and np.array_equal(restored.prior.std, std)
    assert Prior.from_json(flat.to_json()).digest == flat.digest and "std" not in flat.to_json()  # a single twin's prior is as before


def test_bo_with_an_ensemble_prior_through_the_cli(tmp_path: Path) -> None:
    twin = tmp_path / "pair.toml"
    save_physics(PAIR, twin)
    out = tmp_path / "bo"
    argv = ["evolve", "--robot", "twin", "--morphology", "nofoot", "--optimizer", "bo", "--pop", "2", "--gens", "2", "--prior", "twin",
            "--prior-candidates", "12", "--twin", str(twin), *WALK, "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        stored = journal.meta(PRIOR)
        assert len(stored["std"]) == len(stored["mean"]) == 12 and max(stored["std"]) > 0


@pytest.mark.slow  # two fits of 4 evaluations: ~5 s of CPU
def test_twin_fit_writes_an_ensemble_and_says_how_much_its_members_disagree(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    genomes = latin_hypercube(10, genome_length(morphology("nofoot")), np.random.default_rng(2))
    rig = LoggedReality("nofoot", TrialConfig(periods=2, warmup_periods=1), SLIPPERY)
    try:
        for i, g in enumerate(genomes):
            save_npz(rig.walk(g).log, tmp_path / "logs" / f"trial-{i + 1}.npz")  # type: ignore[arg-type]
    finally:
        rig.close()
    out = tmp_path / "twin.toml"
    argv = ["twin", "fit", str(tmp_path / "logs"), "--out", str(out), "--params", "contact.ground_friction,hub.yaw_coulomb_nm", "--servo", "stiff",
            "--evaluations", "4", "--periods", "1", "--workers", "1", "--quiet", "--force"]
    assert main([*argv, "--ensemble", "3"]) == 0
    printed = capsys.readouterr().out
    assert "ensemble of 3 (a bootstrap over the gaits): on the held-out gaits the members' speeds differ by" in printed
    assert "the measured speed is inside their range for" in printed and "an ensemble of 3 (mean-std)" in printed
    twin = load_physics(out)
    assert len(twin.ensemble) == 3 and twin.ensemble[0] == twin.centre().with_values(fit={"member": 1})  # member 1 is the fit itself
    assert len({m.contact.ground_friction for m in twin.ensemble}) == 3  # distinct candidates
    table = tomllib.loads(out.read_text())["fit"]["ensemble"]
    assert table["members"] == 3 and 0.0 <= table["inside_range"] <= 1.0 and len(table["member_spearman"]) == 3
    assert main([*argv, "--ensemble", "5"]) == 2  # more members than candidates: refused before any work
    assert "--ensemble 5: its members are candidates the search walks, and --evaluations is 4" in capsys.readouterr().err
    assert main([*argv, "--ensemble", "0", "--out", str(tmp_path / "one.toml")]) == 0
    assert load_physics(tmp_path / "one.toml").ensemble == ()


def test_a_dry_run_on_an_ensemble_twin_journals_the_members_predictions(tmp_path: Path) -> None:
    twin = tmp_path / "pair.toml"
    save_physics(PAIR, twin)
    out = tmp_path / "dry"
    argv = ["dry-run", "--optimizer", "random", "--pop", "2", "--gens", "1", "--periods", "1", "--warmup", "0", "--rewalk", "0", "--no-live",
            "--twin", str(twin), "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        rows = journal.trial_rows()
    assert len(rows) == 2
    for r in rows:
        e = r["extra"]
        assert len(e["predicted_speeds"]) == 2 and e["predicted_speed"] == pytest.approx(np.mean(e["predicted_speeds"]), rel=1e-12)
        assert e["predicted_speed_std"] == pytest.approx(np.std(e["predicted_speeds"]), rel=1e-12)


def test_bench_twin_walks_an_ensemble_s_own_twin_and_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    twin = tmp_path / "pair.toml"
    save_physics(PAIR, twin)
    assert main(["bench", "twin", "--twin", str(twin), "--repeats", "1"]) == 0
    printed = capsys.readouterr().out
    assert f"--twin {twin}: an ensemble of 2; this walks its own twin" in printed and "stiff servo law, default constants" in printed
    assert "an ensemble of 2 (mean-std)" not in printed  # what it measures is the one twin


def test_the_pool_carries_an_ensemble_as_data_and_returns_its_members() -> None:
    genomes = list(latin_hypercube(3, genome_length(morphology("nofoot")), np.random.default_rng(4)))
    serial, pool = SerialEvaluator("nofoot", TINY, PAIR), PoolEvaluator("nofoot", TINY, 2, PAIR)
    try:
        a, b = list(serial.evaluate(genomes)), list(pool.evaluate(genomes))
    finally:
        serial.close()
        pool.close()
    for x, y in zip(a, b):
        assert x.extra is not None and len(x.extra["ensemble_fitness"]) == 2
        assert y.extra == x.extra and y.result == x.result  # the same twins on this machine, in another process
