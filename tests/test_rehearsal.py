"""Rehearse the real session path: `virtual-bus --link DIR` and `evolve --config examples/virtual-rig.toml`."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hilgait.calibration.file import load_calibration
from hilgait.cli import main
from hilgait.trials.session.journal import Journal

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "virtual-rig.toml"


@pytest.mark.realtime
def test_the_example_config_runs_the_real_evolve_path_on_the_virtual_rig(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Real time is what it rehearses (the stand-in robot on ptys). A session that a busy host made refuse before it
    walked ("the bus is too slow for the safety checks"), or whose trials it made late ten times, is waited for and
    resumed, as its one-line error says."""
    monkeypatch.chdir(tmp_path)
    shutil.copy(EXAMPLE, tmp_path / "rig.toml")
    rig = subprocess.Popen(
        [sys.executable, "-m", "hilgait", "virtual-bus", "--morphology", "static", "--link", "virtual-rig"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "virtual-rig" / "calibration.toml").exists():
            assert rig.poll() is None and time.monotonic() < deadline, rig.stderr.read() if rig.poll() is not None else "rig slow to start"
            time.sleep(0.1)
        assert os.path.realpath("virtual-rig/servos").startswith("/dev/pts/") and os.path.realpath("virtual-rig/encoder").startswith("/dev/pts/")
        assert load_calibration("virtual-rig/calibration.toml").hub.counts_per_lap == 2400.0
        argv = ["evolve", "--config", "rig.toml", "--pop", "2", "--gens", "1", "--periods", "1", "--warmup", "0", "--rewalk", "0", "--no-live", "--out", "s"]
        for k in range(4):
            code = main(argv)
            if code == 0 or k == 3:
                break
            err = capsys.readouterr().err
            busy = "too slow" in err or "a host that could not keep the tick" in err  # refused at its start, or late ticks 10 times
            assert busy and "continue with  hilgait evolve --resume s" in err, err  # a busy host: wait, resume as told
            argv = ["evolve", "--resume", "s", "--no-live"]
            time.sleep(15.0)
        assert code == 0, capsys.readouterr().err
        with Journal.open(tmp_path / "s") as journal:
            assert journal.count_trials()[0] == 2 and journal.settings.robot == "dynamixel"
            assert "counts_per_lap" in journal.meta("calibration")
    finally:
        rig.send_signal(signal.SIGTERM)
        rig.wait(timeout=30)
    assert rig.returncode == 0
    assert not (tmp_path / "virtual-rig" / "servos").exists()  # the links go with the rig


@pytest.mark.realtime  # a signal to a subprocess once it walks (the dry run itself is on simulated time)
def test_ctrl_c_in_a_dry_run_ends_torque_off_with_the_resume_hint_and_no_traceback(tmp_path: Path) -> None:
    """Ctrl-C reaches the whole foreground process group (the twin's predictor too): the dry run, in process on simulated
    time, switches every servo off and says how to resume. It waits for the journal and a few seconds: a busy host only slows it."""
    out = tmp_path / "dry"
    argv = [sys.executable, "-m", "hilgait", "dry-run", "--optimizer", "random", "--pop", "3", "--gens", "1", "--periods", "3", "--warmup", "0", "--rewalk", "0", "--no-live", "--out", str(out)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 120
    while not (out / "journal.sqlite").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    time.sleep(1.0)  # into the first trial (18 s of simulated walking in all: several seconds on any host)
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "termios" not in stderr, stderr
    assert f"continue with  hilgait evolve --resume {out}" in stdout
    assert main(["evolve", "--resume", str(out), "--no-live"]) == 0
    with Journal.open(out) as journal:
        assert journal.count_trials()[0] == 3
