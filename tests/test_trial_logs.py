"""Trial logs: recorded per tick by the runner and the sync loop, saved beside the journal, exchanged as CSV + JSON, refused when broken."""

from __future__ import annotations

import asyncio
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.sim_twin.fit import FitError, LoggedReality, load_logs
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.log import LogError, export_record, load_log, load_npz, save_npz
from hilgait.trial.plan import TrialConfig
from hilgait.trial.runner import TrialRunner
from hilgait.trials.app.hardware import open_twin
from hilgait.trials.app.onrobot import run_rig_session, start_session
from hilgait.trials.app.report import write_report
from hilgait.trials.session.config import parse_config
from hilgait.trials.session.journal import Journal

SHORT = TrialConfig(periods=2, warmup_periods=1)


def _runner_log(morph_name: str = "active", config: TrialConfig = SHORT):
    m = morphology(morph_name)
    g = default_genome(m)
    twin = TwinRobot(m)
    try:
        twin.reset(joint_trajectory(g, m, np.zeros(1), config.timing).q[0])
        with twin:
            outcome, log = asyncio.run(TrialRunner(twin, twin.odometer, config, move_s=0.2).run(g))
    finally:
        twin.close()
    assert outcome.valid
    return outcome, log.record


def test_the_runner_logs_every_tick_goal_reading_and_hub() -> None:
    outcome, rec = _runner_log()
    cfg = SHORT
    n = cfg.ticks_per_period
    assert rec.ticks == (cfg.warmup_periods + cfg.periods) * n + 1
    assert rec.header["morphology"] == "active" and rec.joint_names == morphology("active").joint_names
    assert rec.header["trial"]["periods"] == 2 and rec.header["valid"] is True
    # tick k writes the gait's target for tick k + 1; the last tick writes none
    traj = joint_trajectory(rec.genome, morphology("active"), np.arange(rec.ticks) / cfg.tick_hz, cfg.timing).q
    np.testing.assert_allclose(rec.goal[:-1], traj[1:], atol=1e-6)
    assert np.isnan(rec.goal[-1]).all()
    np.testing.assert_allclose(rec.t, np.arange(rec.ticks) / cfg.tick_hz, atol=1 / 240 + 1e-6)  # simulated time: on schedule, on the physics grid
    assert np.isfinite(rec.q).all() and np.isfinite(rec.q_t).all() and np.isfinite(rec.load).all()  # the twin reads every joint every tick
    # the scored distance is the logged arc at the period boundaries
    assert rec.period_distance().sum() == pytest.approx(outcome.result.distance, abs=1e-5)
    assert rec.measured_speed == pytest.approx(outcome.result.speed, abs=1e-6)


def test_a_round_robin_reading_is_logged_missing_not_repeated() -> None:
    """A joint not read in a tick is NaN in the log (with its own read times for the others), and stays missing in the exchange format."""
    from hilgait.trial.log import recorder_for

    rec = recorder_for("nofoot", SHORT)
    rec.start(10.0)
    for k in range(rec.t.shape[0]):
        q = np.full(4, np.nan)
        q[k % 4] = 0.01 * k  # one joint per tick
        rec.read(k, 10.0 + k / 100, q, 10.0 + k / 100 + 0.001 * np.arange(4), np.full(4, np.nan))
        rec.hub(k, 10.0 + k / 100, 0.001 * k, 0.002, 0.0)
        rec.wrote(k, 10.0 + k / 100 + 0.004, np.zeros(4))
    settings = {"periods": 2, "warmup_periods": 1, "tick_hz": 100.0, "gait_period": 1.0, "duty": 0.6}
    r = rec.record({"morphology": "nofoot", "genome": None, "trial": settings, "valid": True})
    assert np.isfinite(r.q).sum(axis=1).tolist() == [1] * r.ticks
    assert np.isnan(r.q_t[np.isnan(r.q)]).all() and r.q_t[1, 1] == pytest.approx(0.011, abs=1e-6)
    assert r.t[0] == pytest.approx(0.004, abs=1e-6)  # the goal's write time, relative to tick 0


def test_logs_round_trip_through_the_sidecar_and_the_exchange_format(tmp_path: Path) -> None:
    _, rec = _runner_log("static")
    rec = replace(rec, q=rec.q.copy())
    rec.q[5, 2] = np.nan  # a missing read survives
    save_npz(rec, tmp_path / "trial-1.npz")
    back = load_npz(tmp_path / "trial-1.npz")
    hpath, cpath = export_record(back, tmp_path / "x", "trial-1")
    again = load_log(cpath)  # the .csv finds its .json header
    assert again.header == {**back.header}
    for name, a in back.arrays().items():
        np.testing.assert_array_equal(a, again.arrays()[name], err_msg=name)  # bit for bit, NaN where missing
        np.testing.assert_array_equal(a, rec.arrays()[name], err_msg=name)
    header = json.loads(hpath.read_text())
    assert header["data"] == "trial-1.csv" and header["format"] == "hilgait-trial-log"
    lines = cpath.read_text().splitlines()
    assert lines[0].startswith("t,arc,arc_t,arc_sigma,pitch,goal.") and len(lines) == rec.ticks + 1
    assert ",," in lines[6]  # the missing read of tick 5 is an empty cell


def test_a_full_trial_log_is_well_under_100_kB(tmp_path: Path) -> None:
    """The default trial (2 warm-up + 12 scored periods at 100 Hz: 1401 ticks) on the twin, a reality rig and with a rig's jittery read times."""
    _, rec = _runner_log("active", TrialConfig())
    assert save_npz(rec, tmp_path / "a.npz") < 100_000
    jitter = np.random.default_rng(1).uniform(0.0, 0.004, rec.q_t.shape).astype(np.float32)  # a real bus: every read at its own time
    noisy = replace(rec, q_t=rec.q_t + jitter, t=rec.t + jitter[:, 0], arc_t=rec.arc_t + jitter[:, 1])
    size = save_npz(noisy, tmp_path / "b.npz")
    assert (tmp_path / "b.npz").stat().st_size == size < 100_000
    print(f"log sizes: twin {(tmp_path / 'a.npz').stat().st_size} B, jittered read times {size} B")


def test_malformed_truncated_and_foreign_logs_are_refused_naming_the_file(tmp_path: Path) -> None:
    _, rec = _runner_log("nofoot")
    good = tmp_path / "good.npz"
    save_npz(rec, good)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(LogError, match="junk.npz: corrupt or truncated"):
        load_log(junk)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(LogError, match="cut.npz: corrupt or truncated"):
        load_log(cut)
    # a valid trial with fewer ticks than its settings need
    short = replace(rec, **{k: getattr(rec, k)[:50] for k in ("t", "goal", "q", "q_t", "load", "arc", "arc_t", "arc_sigma", "pitch")}).with_header(ticks=50)
    save_npz(short, tmp_path / "short.npz")
    with pytest.raises(LogError, match="short.npz: a valid trial of 50 ticks.*truncated"):
        load_log(tmp_path / "short.npz")
    # an exchange CSV cut short: its header still says how many ticks
    _, cpath = export_record(rec, tmp_path / "x", "t1")
    lines = cpath.read_text().splitlines()
    cpath.write_text("\n".join(lines[:100]) + "\n")
    with pytest.raises(LogError, match="t1.csv: holds 99 ticks, its header says .*truncated"):
        load_log(cpath)
    bad = tmp_path / "x" / "t1.csv"
    bad.write_text(lines[0] + "\n" + "1,2,three\n")
    with pytest.raises(LogError, match="t1.csv: line 2 has 3 of the"):
        load_log(bad)
    cpath.write_text("\n".join(lines[:50]) + "\n" + lines[50][: len(lines[50]) // 2] + "\n")  # cut in the middle of a row
    with pytest.raises(LogError, match=r"t1.csv: line 51 has \d+ of the \d+ columns \(a truncated or edited file\?\)"):
        load_log(cpath)
    # another robot's joints under this morphology's name
    wrong = rec.with_header(morphology="active")
    save_npz(wrong, tmp_path / "wrong.npz")
    with pytest.raises(LogError, match="wrong.npz: joints .* are not the active robot's"):
        load_log(tmp_path / "wrong.npz")
    # logs of two morphologies in one fit
    _, other = _runner_log("static")
    save_npz(other, tmp_path / "static.npz")
    with pytest.raises(FitError, match="static.npz: a static robot's log among nofoot logs"):
        load_logs([good, tmp_path / "static.npz"])


def test_rig_sessions_journal_a_log_and_the_twins_prediction_per_trial(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The on-robot path on the twin (simulated time), as a rig session: every trial and check has its sidecar log and
    extra["predicted_speed"]; the report shows measured vs predicted with the running Spearman; export-logs writes the exchange format."""
    cfg = parse_config({
        "rig": {"robot": "dynamixel", "morphology": "nofoot", "port": "virtual"},
        "session": {
            "optimizer": "random", "pop": 6, "gens": 1, "periods": 1, "warmup_periods": 1, "move_s": 0.2, "rewalk": 1, "rewalk_top": 1, "reference_every": 0,
        },
    })
    folder = tmp_path / "s"
    journal = start_session(folder, cfg)
    with open_twin("nofoot") as rig:
        run_rig_session(journal, rig, cfg, live=False)
    rows = journal.trial_rows()
    assert len(rows) == 6 and all(r["valid"] for r in rows)
    for r in rows:
        log = folder / r["extra"]["log"]
        assert log.name == f"trial-{r['id']}.npz" and r["extra"]["log_bytes"] == log.stat().st_size
        rec = load_npz(log)
        assert rec.header["source"]["id"] == r["id"] and rec.header["result"]["speed"] == pytest.approx(r["speed"])
        # the twin walks the gait from rest in its start pose; the rig session walked it after a move: close, not equal
        assert r["extra"]["predicted_speed"] == pytest.approx(r["speed"], abs=0.05)
    checks = journal.checks()
    assert checks and all("predicted_speed" in c["extra"] and (folder / c["extra"]["log"]).is_file() for c in checks)
    assert len(journal.log_paths()) == 6 + len(checks)
    _, text = write_report(journal)
    journal.close()
    assert "twin predictions: 6 trials" in text and "Spearman rho" in text
    assert (folder / "predictions.csv").read_text().count("\n") == 7
    assert main(["twin", "export-logs", str(folder), "--out", str(tmp_path / "x")]) == 0
    assert len(list((tmp_path / "x").glob("*.csv"))) == 6 + len(checks)
    assert load_log(tmp_path / "x" / "trial-1.json").ticks == 2 * 100 + 1


def test_the_fast_reality_path_logs_its_trials_into_a_session(tmp_path: Path) -> None:
    from hilgait.sim_twin.physics import TwinPhysics
    from hilgait.trials.session.loop import run_session
    from hilgait.trials.session.settings import SessionSettings

    reality = TwinPhysics().with_values(**{"servo": "ax18", "variation.ground_friction": 0.1, "variation.seed": 3})
    s = SessionSettings(morphology="nofoot", optimizer="random", pop=3, gens=1, periods=1, warmup_periods=1)
    with Journal.create(tmp_path / "r", s) as journal:
        run_session(journal, LoggedReality("nofoot", s.trial_config(), reality))
        paths = journal.log_paths()
    assert len(paths) == 3
    recs = [load_log(p) for p in paths]
    assert [r.header["source"]["trial"] for r in recs] == [1, 2, 3] and all(r.header["source"]["robot"] == "reality" for r in recs)


def test_journal_queries_are_not_slowed_by_logs(tmp_path: Path) -> None:
    """Logs are sidecar files: a trial row holds only their name (benchmarks/journal_queries.py measures 800 trials)."""
    _, rec = _runner_log("nofoot")
    from hilgait.trial.outcome import Outcome
    from hilgait.trial.result import TrialResult
    from hilgait.trials.session.settings import SessionSettings

    r = TrialResult(1.0, 0.1, 0.05, 1.0, 0, (0.05, 0.05))
    with Journal.create(tmp_path / "j", SessionSettings(morphology="nofoot")) as journal:
        journal.add_trial(0, 0, np.asarray(rec.genome), Outcome(r, extra={"x": 1.0}, log=rec))
        row = journal.trial_rows()[0]
        size = journal._db.execute("SELECT length(extra) FROM trials").fetchone()[0]
    assert row["extra"]["log"] == "logs/trial-1.npz" and row["extra"]["x"] == 1.0 and size < 100


@pytest.mark.slow  # 4 trials through the real driver: ~7 s of CPU
def test_twin_record_walks_its_design_on_the_virtual_rig_with_logs_and_predictions(tmp_path: Path) -> None:
    """`twin record --dry-run`: the design through the real driver and the virtual rig, on simulated time; every row logged and predicted."""
    out = tmp_path / "rec"
    assert main(["twin", "record", "--dry-run", "--gaits", "3", "--rewalk", "1", "--periods", "1", "--warmup", "1", "--no-live", "--out", str(out)]) == 0
    with Journal.open(out) as journal:
        rows = [r for r in journal.trial_rows() if r["valid"] and not r["failed"]]
        genomes = journal.genomes([r["id"] for r in rows])
        rewalks = journal.checks("rewalk")
        settings = journal.settings
    assert settings.optimizer == "random" and settings.pop == 3 and settings.gens == 1
    from hilgait.trials.app.identify import design

    assert [tuple(g) for g in genomes] == list(design(3, 1)(settings))  # the Latin hypercube, as designed
    assert len(rows) == 3 and len(rewalks) == 1
    for r in rows:
        assert r["extra"]["predicted_speed"] > 0 and (out / r["extra"]["log"]).is_file()
        rec = load_npz(out / r["extra"]["log"])
        assert rec.header["source"]["robot"] == "dry run" and rec.ticks == 201
        assert np.isfinite(rec.load).any() and rec.tel_t.size > 0  # loads from the telemetry round robin, temperatures
