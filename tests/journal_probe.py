"""Reading a running session's journal from a test, beside the writer (a subprocess about to be SIGKILLed)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path


def trials_journaled(folder: Path, generation: int | None) -> int:
    """Trial rows of ``generation`` (None: of every generation) journaled so far (read-only; 0 before the journal exists)."""
    path = folder / "journal.sqlite"
    if not path.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0) as db:
            if generation is None:
                return int(db.execute("SELECT count(*) FROM trials").fetchone()[0])
            return int(db.execute("SELECT count(*) FROM trials WHERE generation = ?", (generation,)).fetchone()[0])
    except sqlite3.OperationalError:  # the journal is being renamed into place
        return 0


def sigkill_after(cmd: list[str], folder: Path, generation: int, trials: int, timeout: float = 120.0) -> None:
    """Run ``cmd`` (a session writing ``folder``) and SIGKILL it once ``trials`` trials of ``generation`` are journaled."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + timeout
        while trials_journaled(folder, generation) < trials and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
