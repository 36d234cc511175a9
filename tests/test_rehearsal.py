"""Ctrl-C in a dry run. The rehearsal of the real session path (`virtual-bus --link DIR`, then `evolve --config
examples/virtual-rig.toml`) is docs/operator.md's, run as written by tests/test_docs.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hilgait.cli import main
from hilgait.trials.session.journal import Journal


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
