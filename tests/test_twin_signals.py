"""SIGTERM and Ctrl-C end a twin session on the pool or on Ray the same way: the resume hint, one line on stderr,
no traceback (a worker's included), exit 130, no process of the session left, a journal that opens.

Real time: a subprocess session with its real workers. The test waits for the first journaled trial and for the
exit (generously, for a loaded host); it does not time how fast the exit is (docs/benchmarks.md measures that)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from journal_probe import trials_journaled

from hilgait.trials.session.journal import Journal

SESSION = ["evolve", "--robot", "twin", "--morphology", "active", "--pop", "8", "--gens", "50", "--periods", "2", "--warmup", "0", "--seed", "2"]


def _alive_in_group(pgid: int) -> list[str]:
    """Processes of process group ``pgid`` that are not zombies (a container's init may never reap them)."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, pgrp, ...
        except OSError:  # gone meanwhile
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(stat.parent.name)
    return alive


@pytest.mark.realtime
@pytest.mark.parametrize(
    ("backend", "signum"),
    [(["--workers", "2"], signal.SIGTERM), (["--workers", "2"], signal.SIGINT), (["--ray", "--workers", "2"], signal.SIGTERM)],
    ids=["pool-SIGTERM", "pool-SIGINT", "ray-SIGTERM"],  # Ctrl-C on Ray needed no change; SIGTERM did (ray.init's handler)
)
def test_a_signal_ends_a_twin_session_with_the_resume_hint(tmp_path: Path, backend: list[str], signum: int) -> None:
    folder = tmp_path / "s"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hilgait", *SESSION, *backend, "--out", str(folder)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 240.0
        while trials_journaled(folder, 0) < 1 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        if signum == signal.SIGINT:
            os.killpg(proc.pid, signum)  # what the terminal does on Ctrl-C: the whole group, workers included
        else:
            proc.send_signal(signum)  # what `kill` or a service manager does: the command only
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["hilgait evolve: interrupted"], err  # no traceback, a worker's included
    assert f"interrupted: continue with  hilgait evolve --resume {folder}" in out
    deadline = time.monotonic() + 30.0
    while _alive_in_group(proc.pid) and time.monotonic() < deadline:  # the pool's or Ray's processes, stopping
        time.sleep(0.1)
    assert _alive_in_group(proc.pid) == []
    with Journal.open(folder) as journal:
        assert journal.count_trials()[0] >= 1
