"""``twin fit``: the twin identified from the logs of a rig with known, perturbed physics predicts held-out gaits better than the default twin."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.fit import FitError, FitSpec, LoggedReality, fit, format_report, physics_value, split_by_genome
from hilgait.sim_twin.fit.replay import make_twin, replay
from hilgait.sim_twin.physics import TwinPhysics, load_physics, save_physics
from hilgait.trial.log import TrialRecord, save_npz
from hilgait.trial.plan import TrialConfig

TINY = TrialConfig(periods=2, warmup_periods=1)
# A rig unlike the default twin: slippery ground, a stiff hub bearing (the CI case: the benchmark fits the servo law too)
REALITY = TwinPhysics().with_values(**{"contact.ground_friction": 0.35, "hub.yaw_coulomb_nm": 0.15})
PARAMS = ("contact.ground_friction", "hub.yaw_coulomb_nm")


def _logs(n: int, morph: str = "nofoot", physics: TwinPhysics = REALITY, seed: int = 2, config: TrialConfig = TINY) -> list[TrialRecord]:
    genomes = latin_hypercube(n, genome_length(morphology(morph)), np.random.default_rng(seed))
    rig = LoggedReality(morph, config, physics)
    try:
        return [rig.walk(g).log for g in genomes]  # type: ignore[misc]
    finally:
        rig.close()


@pytest.fixture(scope="module")
def logs() -> list[TrialRecord]:
    return _logs(12)


def test_replaying_a_log_on_the_rig_that_walked_it_reproduces_it(logs: list[TrialRecord]) -> None:
    twin = make_twin(morphology("nofoot"), REALITY)
    try:
        r = replay(twin, logs[0])
    finally:
        twin.close()
    assert np.degrees(r.q_rms) < 0.5 and r.d_rms < 0.005  # the same physics: only the start pose's read-back (a tick) differs


@pytest.mark.slow  # two fits, one on a process pool: ~12 s of CPU
def test_a_fit_beats_the_default_twin_on_held_out_gaits_and_is_deterministic(logs: list[TrialRecord]) -> None:
    # 8 candidates: the same best twin as 16 (the first 8 held it), at ratios 0.38 / 0.32 / 0.18 against the bounds below
    spec = FitSpec(servo="stiff", params=PARAMS, evaluations=8, periods=1, workers=1, seed=3)
    report = fit(logs, [f"log{i}" for i in range(len(logs))], spec)
    print(format_report(report))
    before, after = report.default, report.laws[0].validation
    assert after["median_abs_speed_error_m_s"] < 0.5 * before["median_abs_speed_error_m_s"]  # clearly better, with a margin
    assert after["joint_rms_deg"] < 0.7 * before["joint_rms_deg"]
    assert after["loss"] < 0.5 * before["loss"]
    assert set(report.test).isdisjoint(report.train) and len(report.test) >= 3
    fitted = report.physics
    assert fitted.servo == "stiff" and fitted.fit["params"].keys() == set(PARAMS)
    assert fitted.fit["fitted"]["median_abs_speed_error_m_s"] == pytest.approx(after["median_abs_speed_error_m_s"])
    # the same seed, the same fit, on any number of workers
    again = fit(logs, [f"log{i}" for i in range(len(logs))], replace(spec, workers=2))
    assert again.laws[0].physics.to_dict() | {"fit": {}} == report.laws[0].physics.to_dict() | {"fit": {}}
    assert again.laws[0].train_loss == report.laws[0].train_loss


def test_the_split_keeps_every_walk_of_a_genome_on_one_side(logs: list[TrialRecord]) -> None:
    records = logs + [logs[0], logs[1]]  # two genomes walked twice
    train, test = split_by_genome(records, 0.3, seed=5)
    assert sorted(train + test) == list(range(len(records)))
    for a, b in ((0, 12), (1, 13)):
        assert (a in test) == (b in test)


def test_twin_fit_writes_a_validated_twin_file_with_its_provenance(tmp_path: Path, logs: list[TrialRecord], capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "logs"
    for i, r in enumerate(logs):
        save_npz(r, folder / f"trial-{i + 1}.npz")
    out = tmp_path / "twin.toml"
    args = ["twin", "fit", str(folder), "--out", str(out), "--params", ",".join(PARAMS), "--evaluations", "4", "--periods", "1", "--workers", "1",
            "--ensemble", "0", "--quiet"]  # one twin: tests/test_ensemble.py writes an ensemble
    assert main([*args, "--servo", "both"]) == 0
    printed = capsys.readouterr().out
    assert "held-out gaits" in printed and "fits the held-out logs better" in printed and f"twin written to {out}" in printed
    twin = load_physics(out)
    table = tomllib.loads(out.read_text())["fit"]
    assert table["trials"] == 12 and len(table["logs"]) == 12 and "rms_q / 2 deg" in table["loss"]
    assert set(table["laws"]) == {"stiff", "ax18"} and table["servo"] == twin.servo
    assert {"default", "fitted", "repeatability", "budget"} <= set(table)


def test_twin_fit_from_an_earlier_twin_keeps_what_it_does_not_fit_and_holds_out_the_fraction_asked(
    tmp_path: Path, logs: list[TrialRecord], capsys: pytest.CaptureFixture[str]
) -> None:
    """A user refining an earlier twin: ``--from`` is the start (its other constants carried over), ``--holdout`` the split."""
    folder = tmp_path / "logs"
    for i, r in enumerate(logs):
        save_npz(r, folder / f"trial-{i + 1}.npz")
    earlier = tmp_path / "earlier.toml"
    save_physics(TwinPhysics().with_values(**{"masses.body_scale": 1.3}), earlier)
    out = tmp_path / "twin.toml"
    args = ["twin", "fit", str(folder), "--from", str(earlier), "--holdout", "0.5", "--out", str(out), "--params", ",".join(PARAMS),
            "--servo", "stiff", "--evaluations", "4", "--periods", "1", "--workers", "1", "--ensemble", "0", "--quiet"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert f"twin written to {out}" in printed and "base twin   fitted twin" in printed and "default twin" not in printed
    assert load_physics(out).masses.body_scale == 1.3
    table = tomllib.loads(out.read_text())["fit"]
    assert table["test_trials"] == 6 and table["train_trials"] == 6 and "0.5 of the gaits" in table["split"]


def test_twin_fit_refuses_what_it_cannot_fit_and_writes_nothing(tmp_path: Path, logs: list[TrialRecord], capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "few"
    for i, r in enumerate(logs[:5]):
        save_npz(r, folder / f"trial-{i + 1}.npz")
    out = tmp_path / "twin.toml"
    assert main(["twin", "fit", str(folder), "--out", str(out), "--quiet", "--workers", "1"]) == 2
    assert "5 gaits logged (5 trials): fitting 8 parameters needs at least 19 different gaits" in capsys.readouterr().err
    (folder / "trial-3.npz").write_bytes(b"\x00" * 100)
    assert main(["twin", "fit", str(folder), "--out", str(out), "--params", "contact.ground_friction", "--quiet"]) == 2
    assert "trial-3.npz: corrupt or truncated" in capsys.readouterr().err
    save_npz(_logs(1, "static")[0], folder / "trial-3.npz")
    assert main(["twin", "fit", str(folder), "--out", str(out), "--params", "contact.ground_friction", "--quiet"]) == 2
    assert "trial-3.npz: a static robot's log among nofoot logs" in capsys.readouterr().err
    assert main(["twin", "fit", str(folder), "--out", str(out), "--params", "ax18.bogus", "--quiet"]) == 2
    assert not out.exists()
    with pytest.raises(FitError, match="none of stiff.position_gain acts on the ax18"):
        fit(logs, [], FitSpec(servo="ax18", params=("stiff.position_gain",)))


def test_an_interrupted_fit_leaves_the_twin_file_as_it_was(
    tmp_path: Path, logs: list[TrialRecord], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    from hilgait.trials.app import identify

    folder = tmp_path / "logs"
    for i, r in enumerate(logs):
        save_npz(r, folder / f"trial-{i + 1}.npz")
    out = tmp_path / "twin.toml"
    out.write_text("version = 1\n")

    def ctrl_c(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(identify, "fit", ctrl_c)
    assert main(["twin", "fit", str(folder), "--out", str(out), "--params", "contact.ground_friction", "--quiet"]) == 130
    assert "nothing written" in capsys.readouterr().out and out.read_text() == "version = 1\n"


def _save(logs: list[TrialRecord], folder: Path) -> Path:
    for i, r in enumerate(logs):
        save_npz(r, folder / f"trial-{i + 1}.npz")
    return folder


@pytest.mark.slow  # two fits replaying 2 periods: ~7 s of CPU
def test_a_fit_worse_on_held_out_gaits_than_its_start_is_written_only_with_force(
    tmp_path: Path, logs: list[TrialRecord], capsys: pytest.CaptureFixture[str]
) -> None:
    """The logs' rig runs the default twin's (stiff) servo law: the ax18 law fitted to them predicts held-out gaits worse than the default twin.

    The logs hold 2 scored periods; --periods is left at its default (4): [fit] says what was replayed.
    """
    folder = _save(logs, tmp_path / "logs")
    out = tmp_path / "twin.toml"
    args = ["twin", "fit", str(folder), "--out", str(out), "--params", ",".join(PARAMS), "--servo", "ax18", "--evaluations", "4", "--workers", "1",
            "--ensemble", "0", "--quiet"]
    assert main(args) == 2
    refused = capsys.readouterr()
    default_loss, fitted_loss = next(line.split()[1:] for line in refused.out.splitlines() if line.split()[:1] == ["loss"])  # the table's loss row
    assert float(fitted_loss) > float(default_loss)
    assert f"worse than the default twin: held-out loss {fitted_loss} (fitted, ax18 law) against {default_loss} (the default twin)" in refused.err
    assert "nothing written" in refused.err and "--force" in refused.err and not out.exists()
    assert "note: --periods 4: the training logs hold 2 scored periods, so 2 were replayed" in refused.out

    assert main([*args, "--force"]) == 0  # the same seed: the same fit
    forced = capsys.readouterr().out
    assert f"--force: written although it predicts the held-out gaits worse: held-out loss {fitted_loss}" in forced and f"twin written to {out}" in forced
    table = tomllib.loads(out.read_text())["fit"]
    assert table["budget"]["periods"] == 2 and "the warm-up and 2 scored periods" in table["loss"]
    assert f"{table['fitted']['loss']:.3g}" == fitted_loss and f"{table['default']['loss']:.3g}" == default_loss


def _fitted_on(path: Path, morph: str, params: tuple[str, ...]) -> Path:
    """A twin file as ``twin fit`` writes it for ``morph``'s logs, with ``params`` fitted (their values the default twin's)."""
    save_physics(TwinPhysics().with_values(fit={"morphology": morph, "params": {k: physics_value(TwinPhysics(), k) for k in params}}), path)
    return path


def test_a_twin_fitted_on_another_morphology_is_refused_unless_only_its_servos_were_fitted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = _fitted_on(tmp_path / "body.toml", "active", ("ax18.latency_s", "masses.body_scale", "contact.ground_friction", "hub.yaw_coulomb_nm"))
    servo = _fitted_on(tmp_path / "servo.toml", "active", ("ax18.latency_s", "ax18.punch_fraction"))
    walk = ["--periods", "1", "--warmup", "0"]

    assert main(["play", "--twin", str(body), "--morphology", "static", *walk]) == 2
    err = capsys.readouterr().err
    assert f"--twin {body} was fitted on the active robot, not the static one" in err
    assert "contact.ground_friction, hub.yaw_coulomb_nm, masses.body_scale" in err and "ax18.latency_s" not in err.split("belong")[0]
    assert "fit a twin on the static robot's logs" in err

    session = tmp_path / "session"
    evolve = ["evolve", "--robot", "twin", "--morphology", "nofoot", "--pop", "4", "--gens", "1", "--periods", "1", "--warmup", "0", "--workers", "1"]
    assert main([*evolve, "--twin", str(body), "--out", str(session)]) == 2
    assert "was fitted on the active robot, not the nofoot one" in capsys.readouterr().err and not session.exists()
    study = tmp_path / "study"
    assert main(["study", "--morphologies", "active", "static", "--twin", str(body), "--pop", "4", "--gens", "1", "--seeds", "1", "--out", str(study)]) == 2
    assert "not the static one" in capsys.readouterr().err and not study.exists()

    assert main(["play", "--twin", str(servo), "--morphology", "static", *walk]) == 0  # the servos' constants carry over
    assert f"--twin {servo}: fitted on the active robot; its fitted ax18.latency_s, ax18.punch_fraction (the servos' only) carry over" in capsys.readouterr().out
    assert main(["play", "--twin", str(body), "--morphology", "active", *walk]) == 0  # its own robot
    assert "fitted on" not in capsys.readouterr().out


def test_twin_fit_from_a_twin_fitted_on_another_morphology_is_refused_naming_both(
    tmp_path: Path, logs: list[TrialRecord], capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "logs"
    for i, r in enumerate(logs):
        save_npz(r, folder / f"trial-{i + 1}.npz")
    body = _fitted_on(tmp_path / "body.toml", "active", ("ax18.latency_s", "masses.body_scale"))
    out = tmp_path / "twin.toml"
    args = ["twin", "fit", str(folder), "--from", str(body), "--out", str(out), "--params", ",".join(PARAMS), "--evaluations", "4", "--workers", "1", "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"--from {body} was fitted on the active robot, not the nofoot one" in err and "the logs are the nofoot robot's" in err
    assert "give --from a twin fitted on the nofoot robot's logs, or leave --from out" in err and "Traceback" not in err
    assert not out.exists()


def test_fit_workers_leave_the_terminals_ctrl_c_to_the_fit() -> None:
    """Ctrl-C reaches the whole process group: a pool worker that took it would print 'Process SpawnPoolWorker-1:' and a traceback."""
    import subprocess
    import sys

    probe = (
        "import os, signal; from hilgait.sim_twin.fit import replay; n = os.nice(0); replay._init_worker([]);"
        " a = signal.getsignal(signal.SIGINT); b = os.nice(0) == n;"
        " replay._init_pool_worker([]); print(a is signal.default_int_handler, b, signal.getsignal(signal.SIGINT) is signal.SIG_IGN, os.nice(0) > n)"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120).stdout  # its own process: it renices
    # A fit without a pool (--workers 1) keeps Ctrl-C and its caller's priority (niceness cannot be lowered back: a test
    # process or a session that fitted in process would run every later real-time trial at a lower priority);
    # only pool workers ignore Ctrl-C and renice.
    assert out.split() == ["True", "True", "True", "True"]
