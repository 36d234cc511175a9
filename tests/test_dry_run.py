"""The dry run: a session through the real driver, encoder reader, tracker, Kalman filter and
asyncio runner, against virtual hardware driven by one twin, in real time.

Trials are kept short (2 scored periods) so the whole file runs in a few minutes.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from hilgait.calibration.file import Calibration, HubCal, save_calibration
from hilgait.robot.safety import SafetyPolicy
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.virtual_rig import AttachmentSpec, start_rig
from hilgait.trials.app.onrobot import run_rig_session, start_session
from hilgait.trials.app.rigs import ENCODER_COUNTS_PER_LAP, open_dry_run
from hilgait.trials.evaluation.rig import SessionStopped
from hilgait.trials.session.config import parse_config
from hilgait.trials.session.journal import Journal
from hilgait.trials.trial.outcome import Invalid

pytestmark = pytest.mark.realtime  # whole sessions on the virtual rig, in real time

SHORT = {"periods": 2, "warmup_periods": 1, "move_s": 0.5, "rewalk": 0}


def _config(pop: int, gens: int, **session: object):
    return parse_config({"rig": {"robot": "dynamixel", "morphology": "active", "port": "virtual"}, "session": {"pop": pop, "gens": gens, **SHORT, **session}})


def _slots(journal: Journal) -> list[tuple[int, int, int]]:
    return [(g, s, n) for (g, s), n in journal.valid_per_slot().items()]


def test_dry_run_completes_a_session_journals_every_trial_and_ends_torque_off(tmp_path: Path) -> None:
    cfg = _config(pop=4, gens=2, reference_every=5)
    journal = start_session(tmp_path / "s", cfg)
    with open_dry_run("active") as rig:
        opt = run_rig_session(journal, rig, cfg, live=False)
        assert not any(rig.handle.truth().torque)  # every servo, read back from the virtual bus
    assert opt.generation == 2
    slots = _slots(journal)
    assert len(slots) == 8 and all(n == 1 for *_, n in slots)
    assert journal.count_trials() == (8, 0)
    ref = journal.checks("reference")
    assert len(ref) == 1 and ref[0]["valid"] and ref[0]["distance"] > 0.2
    rows = journal.trial_rows()
    # Measured by the fused encoder + camera, with an uncertainty, and the servos' temperatures.
    assert all(0.0 < r["extra"]["distance_sigma_m"] < 0.02 and r["extra"]["peak_temperature_c"] > 20 for r in rows)
    assert max(r["distance"] for r in rows) > 0.2


def test_dry_run_survives_injected_faults_and_reruns_invalid_trials(tmp_path: Path) -> None:
    """1% dropped and 1% corrupt replies, a hot servo, the bus silent for 2 s, encoder dropouts, 5% lost frames."""
    faults = Faults(
        drop=0.01, corrupt=0.01, heat=(2, 60.5), silent=(14.0, 2.0), encoder_dropouts=((6.0, 0.3), (22.0, 0.3)), lost_frames=0.05, seed=3
    )
    # A policy with a narrow band so the hot servo's rests take seconds, not minutes.
    policy = SafetyPolicy(start_max_c=60.0, warm_c=59.0, cool_c=58.5, stop_c=61.0)
    cfg = _config(pop=4, gens=2, reference_every=0)
    journal = start_session(tmp_path / "s", cfg)
    with open_dry_run("active", faults, policy) as rig:
        hot = threading.Timer(30.0, rig.handle.inject, kwargs={"heat": (4, 62.0)})  # a servo overheats mid-session
        hot.start()
        try:
            opt = run_rig_session(journal, rig, replace(cfg, safety=policy), live=False)
        finally:
            hot.cancel()
        assert not any(rig.handle.truth().torque)
    assert opt.generation == 2
    slots = _slots(journal)
    assert len(slots) == 8 and all(n == 1 for *_, n in slots)  # every slot valid exactly once: re-run, nothing lost
    rows = journal.trial_rows()
    invalid = [r for r in rows if not r["valid"]]
    assert all(r["reason"] for r in invalid)  # each says why
    kinds = {r["invalid"] for r in invalid}
    assert kinds <= {Invalid.BUS_LOST, Invalid.SERVO_FAULT, Invalid.OVERHEAT, Invalid.TRACKING_LOST, Invalid.VOLTAGE, Invalid.OVERLOAD, Invalid.OVERRUN}, kinds
    assert Invalid.BUS_LOST in kinds or Invalid.OVERHEAT in kinds  # the silent bus or the hot servo stopped at least one trial


def test_operator_abort_stops_cleanly_and_resume_finishes_the_session(tmp_path: Path) -> None:
    cfg = _config(pop=4, gens=2, reference_every=0, optimizer="random")
    journal = start_session(tmp_path / "s", cfg)
    commands: queue.Queue[str] = queue.Queue()
    with open_dry_run("active", camera=False) as rig:
        threading.Timer(7.0, commands.put, args=("abort",)).start()
        with pytest.raises(SessionStopped, match="aborted by the operator"):
            run_rig_session(journal, rig, cfg, live=False, commands=commands)
        assert not any(rig.handle.truth().torque)
        done_before = journal.count_trials()[0]
        assert 0 < done_before < 8
        run_rig_session(journal, rig, cfg, live=False)  # resume: the same journal, the rest of the trials
        assert not any(rig.handle.truth().torque)
    slots = _slots(journal)
    assert len(slots) == 8 and all(n == 1 for *_, n in slots)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signalled_rig_session_turns_torque_off_and_resumes(tmp_path: Path, signum: int) -> None:
    """The real CLI on the hardware path (`evolve --config`), pointed at virtual servos and a virtual encoder."""
    encoder = AttachmentSpec("hilgait.sim_twin.virtual_encoder:VirtualEncoder", {"counts_per_lap": ENCODER_COUNTS_PER_LAP})
    with start_rig("nofoot", attachments=[encoder]) as rig:
        cal = tmp_path / "calibration.toml"
        save_calibration(Calibration(hub=HubCal(counts_per_lap=ENCODER_COUNTS_PER_LAP)), cal)
        config = tmp_path / "rig.toml"
        config.write_text(
            f'[rig]\nrobot = "dynamixel"\nmorphology = "nofoot"\nport = "{rig.port}"\nencoder_port = "{rig.attachments[0]["port"]}"\n'
            f'calibration = "{cal}"\nreply_margin_ms = 20.0\n[session]\noptimizer = "random"\npop = 3\ngens = 2\nperiods = 2\nwarmup_periods = 1\nmove_s = 0.5\nreference_every = 0\nrewalk = 0\n'
        )
        out = tmp_path / "session"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        proc = subprocess.Popen([sys.executable, "-m", "hilgait", "evolve", "--config", str(config), "--no-live", "--out", str(out)], env=env, stderr=subprocess.PIPE, stdout=subprocess.PIPE)
        deadline = time.monotonic() + 60
        while not any(rig.truth().torque) and time.monotonic() < deadline:  # wait until it is walking
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(signum)
        proc.wait(timeout=30)
        assert proc.returncode != 0
        assert not any(rig.truth().torque)
        resumed = subprocess.run([sys.executable, "-m", "hilgait", "evolve", "--resume", str(out), "--no-live"], env=env, capture_output=True, text=True, timeout=240)
        assert resumed.returncode == 0, resumed.stderr
        assert not any(rig.truth().torque)
    with Journal.open(out) as journal:
        slots = _slots(journal)
    assert len(slots) == 6 and all(n == 1 for *_, n in slots)
