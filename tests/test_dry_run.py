"""The dry run: a session through the real driver, encoder reader, tracker, Kalman filter and
asyncio runner, against virtual hardware driven by one twin.

Most tests run it in process on simulated time (``SimRig``): deterministic at any host load, so
they assert exact outcomes (which trial a fault stops, that the same seed gives the same journal).
A few run the real-time path (the rig process on ptys), which is what they test; those tolerate a
busy host. Trials are kept short (2 scored periods).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from journal_probe import cut_after

from hilgait.calibration.file import Calibration, HubCal, save_calibration
from hilgait.cli import main
from hilgait.robot.readplan import FIX, BusTooSlow
from hilgait.robot.safety import SafetyPolicy
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.pty_rig import AttachmentSpec, start_rig
from hilgait.trial.outcome import Invalid
from hilgait.trials.app.hardware import DRY_RUN_FAULTS, ENCODER_COUNTS_PER_LAP, Rig, open_dry_run
from hilgait.trials.app.onrobot import CLOCK, SIMULATED, WALL, bus_too_slow_hint, run_rig_session, start_session
from hilgait.trials.evaluation.robot import SessionStopped
from hilgait.trials.session.config import parse_config
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import TrialError

SHORT = {"periods": 2, "warmup_periods": 1, "move_s": 0.5, "rewalk": 0, "reference_every": 0}
BRIEF = {"periods": 1, "warmup_periods": 0}  # a fault test's trials: 0.5 s into the pose, 1 s of walking (trial 2 walks at ~1.8-3.3 s)
# A policy with a narrow band: a hot servo's rests take seconds of (simulated) time, not minutes.
NARROW = SafetyPolicy(start_max_c=60.0, warm_c=59.0, cool_c=58.5, stop_c=61.0)


def _config(pop: int, gens: int, **session: object):
    return parse_config({"rig": {"robot": "dynamixel", "morphology": "active", "port": "virtual"}, "session": {"pop": pop, "gens": gens, **SHORT, **session}})


def _slots(journal: Journal) -> list[tuple[int, int, int]]:
    return [(g, s, n) for (g, s), n in journal.valid_per_slot().items()]


def _sim(rig: Rig) -> SimRig:
    assert isinstance(rig.handle, SimRig)
    return rig.handle


def when_walking(sim: SimRig, after_s: float, fn: Callable[[], Any]) -> None:
    """Run ``fn`` once every servo's torque has been on for ``after_s`` of simulated time (mid-trial), checked every 50 ms."""
    state: dict[str, float | None] = {"since": None}

    def check() -> None:
        now = sim.clock.now()
        if not all(sim.truth().torque):
            state["since"] = None
        elif state["since"] is None:
            state["since"] = now
        elif now - state["since"] >= after_s:
            fn()
            return
        sim.at(now + 0.05, check)

    sim.at(sim.clock.now() + 0.05, check)


def _session(tmp_path: Path, faults: Faults, pop: int = 2, gens: int = 1, policy: SafetyPolicy = SafetyPolicy(), camera: bool = True,
             during: Callable[[SimRig], None] | None = None, **session: object) -> tuple[Journal, dict[str, Any]]:
    """A random-search dry run on simulated time (no elite walks unless asked); returns the journal (closed) and what the rig saw."""
    cfg = replace(_config(pop, gens, **{"optimizer": "random", "reevaluate_elite": False, **BRIEF, **session}), safety=policy)
    journal = start_session(tmp_path / "s", cfg)
    with journal, open_dry_run("active", faults, policy, camera=camera) as rig:
        sim = _sim(rig)
        if during is not None:
            during(sim)
        seen: dict[str, Any] = {}
        try:
            run_rig_session(journal, rig, cfg, live=False)
        except SessionStopped as exc:
            seen["stopped"] = str(exc)
        seen["truth"] = sim.truth()
        seen["feed"] = rig.odometer.camera  # type: ignore[attr-defined]
        seen["filter"] = rig.odometer.filter.stats  # type: ignore[attr-defined]
        seen["encoder"] = rig.odometer.encoder.stats  # type: ignore[attr-defined]
        seen["sim_time"] = sim.clock.now()
        seen["kinds"] = [r["invalid"] for r in journal.trial_rows() if not r["valid"]]
        seen["slots"] = _slots(journal)
    return journal, seen


def _all_valid_once(seen: dict[str, Any], trials: int) -> None:
    assert len(seen["slots"]) == trials and all(n == 1 for *_, n in seen["slots"]), seen["slots"]  # re-run, nothing lost
    assert not any(seen["truth"].torque)  # every servo off, read back from the virtual bus


# -- simulated time ------------------------------------------------------------------------------------------


def test_dry_run_completes_a_session_journals_every_trial_and_ends_torque_off(tmp_path: Path) -> None:
    cfg = _config(pop=4, gens=1, reference_every=3)
    journal = start_session(tmp_path / "s", cfg, **{CLOCK: SIMULATED})
    with open_dry_run("active") as rig:
        opt = run_rig_session(journal, rig, cfg, live=False)
        sim = _sim(rig)
        assert not any(sim.truth().torque)
        assert sim.clock.now() > 5 * 3.5  # four trials and a reference walk of 3.5 s each, on the simulated clock
    assert opt.generation == 1
    slots = _slots(journal)
    assert len(slots) == 4 and all(n == 1 for *_, n in slots)
    assert journal.count_trials() == (4, 0)
    ref = journal.checks("reference")
    assert len(ref) == 1 and ref[0]["valid"] and ref[0]["distance"] > 0.2
    rows = journal.trial_rows()
    # Measured by the fused encoder + camera, with an uncertainty, the servos' temperatures and the twin's prediction.
    assert all(0.0 < r["extra"]["distance_sigma_m"] < 0.02 and r["extra"]["peak_temperature_c"] > 20 for r in rows)
    assert all("predicted_speed" in r["extra"] for r in rows)  # on simulated time every prediction is waited for
    assert max(r["distance"] for r in rows) > 0.2
    assert journal.meta(CLOCK) == SIMULATED


def _journal_dump(folder: Path) -> dict[str, Any]:
    """Every table of the journal without its wall-clock fields, and every trial log's arrays and header (minus its folder)."""
    db = sqlite3.connect(folder / "journal.sqlite")
    out: dict[str, Any] = {}
    for (table,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"):
        cur = db.execute(f"SELECT * FROM {table}")  # noqa: S608 (table names from sqlite_master)
        cols = [d[0] for d in cur.description]
        rows = []
        for values in cur.fetchall():
            row = dict(zip(cols, values))
            row.pop("wall_time", None)
            if row.get("extra"):
                row["extra"] = {k: v for k, v in json.loads(row["extra"]).items() if k != "log_bytes"}  # the log's size holds its folder's name
            rows.append(row)
        out[table] = json.dumps(rows, sort_keys=True)  # as text: NaN equals NaN, every float to its last bit
    db.close()
    logs = {}
    for path in sorted((folder / "logs").glob("*.npz")):
        with np.load(path) as npz:
            arrays = {k: npz[k] for k in npz.files}
        header = json.loads(str(arrays.pop("header")))
        header["source"].pop("session")
        logs[path.name] = (header, arrays)
    out["logs"] = logs
    return out


def test_the_same_seed_gives_the_same_journal_number_for_number(tmp_path: Path) -> None:
    """Dropped and corrupt replies, lost frames, a bus gone silent mid-trial: twice, in one process; every number the same
    (both runs are on this machine in this run: exact equality, no tolerance)."""
    faults = Faults(drop=0.02, corrupt=0.02, lost_frames=0.1, usb_latency_ms=1.0, seed=5)
    dumps = []
    for k in range(2):
        journal, seen = _session(tmp_path / f"run{k}", faults, pop=2, gens=2, reevaluate_elite=True,
                                 during=lambda sim: when_walking(sim, 1.5, lambda: sim.inject(silent=1.0)))
        assert Invalid.BUS_LOST in seen["kinds"]
        dumps.append((_journal_dump(tmp_path / f"run{k}" / "s"), seen["sim_time"], dict(seen["truth"].stats)))
    (a, t_a, stats_a), (b, t_b, stats_b) = dumps
    assert t_a == t_b and stats_a == stats_b  # the same bytes on the bus, to the simulated microsecond
    assert a.keys() == b.keys()
    for table in a:
        if table == "logs":
            assert a[table].keys() == b[table].keys() and len(a[table]) >= 5
            for name, (header, arrays) in a[table].items():
                other_header, other = b[table][name]
                assert header == other_header, name
                assert arrays.keys() == other.keys() and all(np.array_equal(arrays[k], other[k], equal_nan=True) for k in arrays), name
        else:
            assert a[table] == b[table], table
    assert len(json.loads(a["trials"])) >= 5 and len(json.loads(a["checks"])) == 2 and len(json.loads(a["states"])) == 3


def test_dropped_replies_are_retried_and_every_trial_is_valid(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, replace(DRY_RUN_FAULTS, drop=0.05, seed=1))
    assert seen["truth"].stats["dropped"] > 50
    _all_valid_once(seen, 2)
    assert not seen["kinds"]


def test_corrupt_replies_are_retried_and_every_trial_is_valid(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, replace(DRY_RUN_FAULTS, corrupt=0.05, seed=2))
    assert seen["truth"].stats["corrupted"] > 50
    _all_valid_once(seen, 2)
    assert not seen["kinds"]


def test_a_servo_that_starts_hot_is_rested_and_one_that_overheats_mid_trial_stops_it(tmp_path: Path) -> None:
    """Servo 2 starts at 60.5 C (above start_max 60): the session rests it, torque off, to 58.5 C before the first trial.
    Servo 4 jumps to 62 C in a trial (stop at 61): that trial is an overheat, re-run after a rest."""
    journal, seen = _session(
        tmp_path, replace(DRY_RUN_FAULTS, heat=(2, 60.5)), policy=NARROW, during=lambda sim: when_walking(sim, 2.0, lambda: sim.inject(heat=(4, 62.0))),
    )
    assert seen["kinds"] == [Invalid.OVERHEAT]
    _all_valid_once(seen, 2)
    assert max(seen["truth"].temperature) < NARROW.warm_c
    assert seen["sim_time"] > 3 * 1.5 + 8.0  # the rests took simulated time: cooling 60.5 -> 58.5 C alone is ~9 s


def test_a_battery_that_sags_mid_trial_stops_it_and_then_the_session(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, DRY_RUN_FAULTS, during=lambda sim: when_walking(sim, 2.0, lambda: sim.inject(voltage=9.8)))
    assert seen["kinds"] == [Invalid.VOLTAGE]
    assert "supply reads 9.8" in seen["stopped"] and "--resume" in seen["stopped"]  # below the start window: the session stops, resumable
    assert not any(seen["truth"].torque)


def test_a_bus_that_goes_silent_mid_trial_loses_that_trial_and_the_session_waits_for_it(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, DRY_RUN_FAULTS, during=lambda sim: when_walking(sim, 2.0, lambda: sim.inject(silent=2.0)))
    assert seen["kinds"] == [Invalid.BUS_LOST]
    _all_valid_once(seen, 2)


def test_the_silent_fault_of_the_spec_starts_on_the_rigs_clock(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, replace(DRY_RUN_FAULTS, silent=(2.5, 2.0)))  # in the second trial
    assert seen["kinds"] == [Invalid.BUS_LOST]
    _all_valid_once(seen, 2)


def test_an_encoder_dropout_without_a_camera_loses_tracking_and_the_trial_is_re_run(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, replace(DRY_RUN_FAULTS, lost_frames=0.0), camera=False,
                             during=lambda sim: when_walking(sim, 2.0, lambda: sim.inject(encoder_dropout=0.7)))
    assert seen["kinds"] == [Invalid.TRACKING_LOST]
    _all_valid_once(seen, 2)


def test_an_encoder_dropout_of_the_spec_is_ridden_over_by_the_camera(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, replace(DRY_RUN_FAULTS, encoder_dropouts=((2.0, 0.3),), lost_frames=0.0))
    assert not seen["kinds"]
    _all_valid_once(seen, 2)
    assert seen["filter"].accepted["camera"] > 50 and seen["filter"].accepted["encoder"] > 500
    lines = seen["encoder"].lines
    assert lines < 250 * seen["sim_time"] - 0.25 * 250  # 0.3 s of 250 Hz lines never came


def test_lost_camera_frames_are_counted_and_the_trials_stay_valid(tmp_path: Path) -> None:
    journal, seen = _session(tmp_path, replace(DRY_RUN_FAULTS, lost_frames=0.3, seed=4))
    feed = seen["feed"]
    assert 0.2 < feed.lost_reasons["no frame"] / feed.frames < 0.4
    assert feed.frames == pytest.approx(30.0 * seen["sim_time"], abs=2)  # 30 frames a simulated second
    assert not seen["kinds"]
    _all_valid_once(seen, 2)


def test_operator_abort_stops_cleanly_and_resume_finishes_the_session(tmp_path: Path) -> None:
    cfg = _config(pop=2, gens=2, optimizer="random", reevaluate_elite=False)
    journal = start_session(tmp_path / "s", cfg)
    commands: queue.Queue[str] = queue.Queue()
    with open_dry_run("active", camera=False) as rig:
        sim = _sim(rig)
        sim.at(5.0, lambda: commands.put("abort"))  # in the second trial, on the simulated clock (the operator's key is seen within 50 ms)
        with pytest.raises(SessionStopped, match="aborted by the operator"):
            run_rig_session(journal, rig, cfg, live=False, commands=commands)
        assert not any(sim.truth().torque)
        done_before = journal.count_trials()[0]
        assert 0 < done_before < 4
        run_rig_session(journal, rig, cfg, live=False)  # resume: the same journal, the rest of the trials
        assert not any(sim.truth().torque)
    slots = _slots(journal)
    assert len(slots) == 4 and all(n == 1 for *_, n in slots)


def test_a_dry_run_resumes_on_simulated_time_as_it_started(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "dry"
    argv = ["dry-run", "--optimizer", "random", "--pop", "2", "--gens", "1", "--periods", "1", "--warmup", "0", "--rewalk", "0", "--no-live", "--out", str(out)]
    assert main(argv) == 0
    assert "simulated time" in capsys.readouterr().out
    with Journal.open(out) as journal:
        assert journal.meta(CLOCK) == SIMULATED and journal.count_trials()[0] == 2
    cut_after(out, 1)  # a crash after the first trial
    assert main(["evolve", "--resume", str(out), "--no-live"]) == 0
    said = capsys.readouterr().out
    assert f"resuming the dry run in {out} on simulated time, as it started" in said and "simulated time: " in said, said
    with Journal.open(out) as journal:
        assert journal.count_trials()[0] == 2
    assert main(["evolve", "--resume", str(out), "--no-live"]) == 0  # ended: said so, the summary again, no rig opened
    said = capsys.readouterr().out
    assert f"{out}: the session has ended, nothing is left to walk (the rig was not opened)" in said and "simulated time: " not in said, said
    assert "stopped: generations: 1 >= 1; 2 valid and 0 invalid trials" in said


def test_a_bus_too_slow_on_simulated_time_names_the_modeled_usb_time_and_how_to_resume(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "dry"
    argv = ["dry-run", "--usb-latency-ms", "16", "--optimizer", "random", "--pop", "2", "--gens", "1", "--periods", "1", "--warmup", "0",
            "--rewalk", "0", "--no-live", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "the bus is too slow for the safety checks" in err and "models 16 ms of USB time a reply" in err and "sudo" not in err, err
    assert err.strip().endswith(f"then continue with  hilgait evolve --resume {out}") and "Traceback" not in err


def test_the_bus_too_slow_hint_on_the_virtual_rig_blames_the_host_with_its_load() -> None:
    resume = "continue with  hilgait evolve --resume s"
    hint = bus_too_slow_hint("virtual", FIX, 3.24, 2, 0.0, resume)
    assert "the virtual rig on this computer" in hint and "load average 3.2 on 2 cores" in hint and "sudo" not in hint
    assert hint.endswith(f"; then {resume}")
    assert bus_too_slow_hint("hardware", FIX, 3.24, 2, 0.0, "") == FIX  # a USB adapter: its latency timer


# -- real time: the rig process on ptys ------------------------------------------------------------------------


def on_a_busy_host(fn: Callable[[], Any], tries: int = 3, wait_s: float = 20.0) -> Any:
    """Run a real-time dry run; a host too busy for the bus's safety checks (``BusTooSlow``) is waited for and tried again."""
    for k in range(tries):
        try:
            return fn()
        except BusTooSlow:
            if k == tries - 1:
                raise
            time.sleep(wait_s)


@pytest.mark.realtime
def test_the_real_time_dry_run_survives_combined_faults_and_reruns_invalid_trials(tmp_path: Path) -> None:
    """Real time is what this tests (the rig process on ptys, the camera thread, the runner's odometry task): 1% dropped
    and 1% corrupt replies, a hot servo, the bus silent for 2 s, an encoder dropout, 5% lost frames, a servo overheating
    mid-session. Which trials the faults stop depends on the host's timing, so only their kinds and the outcome are checked.
    The hot servo rests to 1 C below its stop (``tight``): a rest in real time, seconds rather than the 15 s to ``NARROW``'s.
    A host too busy for the bus check is waited for and the run started again; one too busy to keep the tick (a slot lost
    to overruns at every attempt, ``TrialError``) is waited for and the session resumed."""
    faults = Faults(
        drop=0.01, corrupt=0.01, heat=(2, 60.5), silent=(14.0, 2.0), encoder_dropouts=((6.0, 0.3), (18.0, 0.3)), lost_frames=0.05, seed=3
    )
    cfg = _config(pop=4, gens=2, **BRIEF)  # eight 1.5 s trials, the re-runs and one rest
    tight = SafetyPolicy(start_max_c=60.0, warm_c=60.0, cool_c=60.0, stop_c=61.0)

    def walk() -> tuple[Journal, Any]:
        folder = tmp_path / f"s{len(list(tmp_path.iterdir()))}"
        journal = start_session(folder, cfg)
        for attempt in range(3):
            with open_dry_run("active", faults, tight, realtime=True) as rig:
                hot = threading.Timer(12.0, rig.handle.inject, kwargs={"heat": (4, 61.0)})  # type: ignore[union-attr]
                hot.start()
                try:
                    opt = run_rig_session(journal, rig, replace(cfg, safety=tight), live=False)
                except TrialError:  # a host too busy to keep the tick for one slot's every attempt: wait, resume as it says
                    if attempt == 2:
                        raise
                    opt = None
                finally:
                    hot.cancel()
                assert not any(rig.handle.truth().torque)  # type: ignore[union-attr]
            if opt is not None:
                return journal, opt
            time.sleep(20.0)
        raise AssertionError("unreachable")

    journal, opt = on_a_busy_host(walk)
    assert opt.generation == 2
    slots = _slots(journal)
    assert len(slots) == 8 and all(n == 1 for *_, n in slots)  # every slot valid exactly once: re-run, nothing lost
    rows = journal.trial_rows()
    invalid = [r for r in rows if not r["valid"]]
    assert all(r["reason"] for r in invalid)  # each says why
    kinds = {r["invalid"] for r in invalid}
    assert kinds <= {Invalid.BUS_LOST, Invalid.SERVO_FAULT, Invalid.OVERHEAT, Invalid.TRACKING_LOST, Invalid.VOLTAGE, Invalid.OVERLOAD, Invalid.OVERRUN}, kinds
    assert Invalid.BUS_LOST in kinds or Invalid.OVERHEAT in kinds  # the silent bus or the hot servo stopped at least one trial


@pytest.mark.realtime
def test_a_real_time_dry_run_resumes_in_real_time(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--realtime`` keeps the pty path, and its resume takes it again. Real time is what it tests; a busy host is waited for."""
    out = tmp_path / "dry"
    argv = ["dry-run", "--realtime", "--optimizer", "random", "--pop", "2", "--gens", "1", "--periods", "1", "--warmup", "0", "--rewalk", "0",
            "--no-live", "--out", str(out)]
    said = ""
    for k in range(3):
        code = main(argv)
        if code == 0 or k == 2:
            break
        refused = capsys.readouterr()
        said += refused.out
        assert "too slow" in refused.err and f"continue with  hilgait evolve --resume {out}" in refused.err, refused.err
        argv = ["evolve", "--resume", str(out), "--no-live"]  # a busy host refused before walking: wait, resume as told
        time.sleep(20.0)
    assert code == 0
    said += capsys.readouterr().out
    assert "real time (the rig process on ptys)" in said
    with Journal.open(out) as journal:
        assert journal.meta(CLOCK) == WALL
    cut_after(out, 1)  # a crash after the first trial
    code = main(["evolve", "--resume", str(out), "--no-live"])
    said = capsys.readouterr()
    assert f"resuming the dry run in {out} on real time, as it started" in said.out, said
    assert code == 2 and "too slow" in said.err or code == 0 and "simulated time: " not in said.out, said  # 2: a busy host's refusal
    with Journal.open(out) as journal:
        assert journal.count_trials()[0] == (2 if code == 0 else 1)


def _until_not_busy(argv: list[str], env: dict[str, str], tries: int = 4, wait_s: float = 15.0) -> subprocess.CompletedProcess:
    """Run a real-time CLI command; one that a busy host made refuse ("the bus is too slow") is waited for and run again."""
    for k in range(tries):
        done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
        if done.returncode == 0 or "too slow" not in done.stderr or k == tries - 1:
            return done
        time.sleep(wait_s)
    raise AssertionError("unreachable")


@pytest.mark.realtime
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signalled_rig_session_turns_torque_off_and_resumes(tmp_path: Path, signum: int) -> None:
    """The real CLI on the hardware path (`evolve --config`), pointed at virtual servos and a virtual encoder on ptys:
    real time is what it tests (signals, serial ports). It waits for the session to walk; a session a busy host refused
    (the bus too slow for the safety checks) is tried again after a wait. Both signals end it torque off with the resume
    command; the resume is walked after SIGINT (after SIGTERM the journal is the same)."""
    encoder = AttachmentSpec("hilgait.sim_twin.virtual_encoder:VirtualEncoder", {"counts_per_lap": ENCODER_COUNTS_PER_LAP})
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with start_rig("nofoot", attachments=[encoder]) as rig:
        cal = tmp_path / "calibration.toml"
        save_calibration(Calibration(hub=HubCal(counts_per_lap=ENCODER_COUNTS_PER_LAP)), cal)
        config = tmp_path / "rig.toml"
        config.write_text(
            f'[rig]\nrobot = "dynamixel"\nmorphology = "nofoot"\nport = "{rig.port}"\nencoder_port = "{rig.attachments[0]["port"]}"\n'
            f'calibration = "{cal}"\nreply_margin_ms = 20.0\n[session]\noptimizer = "random"\npop = 2\ngens = 1\nperiods = 1\nwarmup_periods = 0\nmove_s = 0.5\nreference_every = 0\nrewalk = 0\nreevaluate_elite = false\n'
        )
        for attempt in range(4):
            out = tmp_path / f"session{attempt}"
            proc = subprocess.Popen([sys.executable, "-m", "hilgait", "evolve", "--config", str(config), "--no-live", "--out", str(out)],
                                    env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            deadline = time.monotonic() + 120
            while not any(rig.truth().torque) and time.monotonic() < deadline and proc.poll() is None:  # wait until it is walking
                time.sleep(0.1)
            if proc.poll() is None:
                break
            _, err = proc.communicate()
            assert "too slow" in err, err  # refused by a busy host before it walked: wait, try again
            time.sleep(15.0)
        time.sleep(1.0)
        proc.send_signal(signum)
        said, err = proc.communicate(timeout=60)
        assert proc.returncode != 0
        assert not any(rig.truth().torque)
        assert f"hilgait evolve --resume {out}" in said + err and "Traceback" not in err, (said, err)
        if signum == signal.SIGTERM:  # the same journal as after SIGINT: its resume is walked once, there
            return
        resumed = _until_not_busy([sys.executable, "-m", "hilgait", "evolve", "--resume", str(out), "--no-live"], env)
        assert resumed.returncode == 0, resumed.stderr
        assert not any(rig.truth().torque)
    with Journal.open(out) as journal:
        slots = _slots(journal)
    assert len(slots) == 2 and all(n == 1 for *_, n in slots)
