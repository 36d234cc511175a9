"""Reading a running session's journal from a test, beside the writer (a subprocess about to be SIGKILLed), and cutting a
finished one back to where a crash would have left it."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

from hilgait.trials.session.rewalk import CANDIDATES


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


def cut_after(folder: Path, trials: int) -> None:
    """Leave ``folder``'s journal as a crash after its first ``trials`` trials would have: the later trials and the checks
    made after them gone, and the statistics of the generations those trials ended and the states after them (a
    generation's end and the next state are one transaction in the journal)."""
    with sqlite3.connect(folder / "journal.sqlite") as db:
        last, = db.execute("SELECT id FROM trials ORDER BY id LIMIT 1 OFFSET ?", (trials - 1,)).fetchone()
        g, = db.execute("SELECT generation FROM trials WHERE id > ? ORDER BY id LIMIT 1", (last,)).fetchone()
        db.execute("DELETE FROM trials WHERE id > ?", (last,))
        db.execute("DELETE FROM checks WHERE after_trial > ?", (last,))
        db.execute("DELETE FROM generations WHERE generation >= ?", (g,))
        db.execute("DELETE FROM states WHERE generation > ?", (g,))
        db.execute("DELETE FROM meta WHERE key = ?", (CANDIDATES,))
    db.close()
