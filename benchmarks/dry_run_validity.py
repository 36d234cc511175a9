"""Dry-run validity: how many trials of fault-free default dry runs end invalid, and how many dry runs fail.

Runs ``hilgait dry-run --no-live`` (the defaults: active, GA 6 x 2, 4 scored
periods, no injected faults) ``--runs`` times, one after another, each in its
own session folder, and reads every walk back from its journal (population
trials and the reference/elite checks). Prints per run its exit code and the
invalid walks by kind, then the invalid-walk rate over all runs, with host
overruns ("control loop overrun": the machine, not the robot) reported apart
and left out of the rate, and the number of failed dry runs (exit code not 0).
The goal (issue 13): <= 2 % invalid, 0 failed runs in 20. Measured, not
asserted; the load average is printed because the machine is shared.

    .venv/bin/python benchmarks/dry_run_validity.py [--runs 20] [--keep DIR]
"""

from __future__ import annotations

import argparse
import collections
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OVERRUN = "control loop overrun"


def walks(folder: Path) -> list[tuple[bool, str]]:
    """(valid, kind) of every walk the session journaled: population trials and checks."""
    db = folder / "journal.sqlite"
    if not db.exists():
        return []
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = []
        for table in ("trials", "checks"):
            rows += [(bool(v), k or "") for v, k in con.execute(f"SELECT valid, invalid FROM {table}")]  # noqa: S608 (fixed names)
        return rows
    finally:
        con.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--keep", type=Path, default=None, help="keep the session folders here (default: a temporary folder)")
    args = ap.parse_args()
    hilgait = Path(sys.executable).with_name("hilgait")
    root = args.keep or Path(tempfile.mkdtemp(prefix="dry-run-validity-"))
    root.mkdir(parents=True, exist_ok=True)
    kinds: collections.Counter[str] = collections.Counter()
    total = invalid = overruns = failed = 0
    print(f"load average before: {os.getloadavg()}")
    start = time.monotonic()
    for run in range(args.runs):
        out = root / f"run{run:02d}"
        t = time.monotonic()
        proc = subprocess.run([str(hilgait), "dry-run", "--no-live", "--out", str(out)], cwd=root, capture_output=True, text=True)
        if proc.returncode:
            out.mkdir(parents=True, exist_ok=True)
            (out / "dry-run.stderr").write_text(proc.stderr)
        rows = walks(out)
        bad = collections.Counter(k for v, k in rows if not v)
        kinds.update(bad)
        total += len(rows)
        overruns += bad[OVERRUN]
        invalid += sum(n for k, n in bad.items() if k != OVERRUN)
        failed += proc.returncode != 0
        tail = (proc.stderr.strip().splitlines() or [""])[-1][:160]
        print(f"run {run + 1}/{args.runs}: exit {proc.returncode}, {len(rows)} walks, invalid {dict(bad) or 0}, "
              f"{time.monotonic() - t:.0f} s, load {os.getloadavg()[0]:.1f}" + (f"\n    {tail}" if proc.returncode else ""), flush=True)
    counted = total - overruns
    rate = 100.0 * invalid / counted if counted else float("nan")
    print(f"load average after:  {os.getloadavg()}; {time.monotonic() - start:.0f} s for {args.runs} runs; folders in {root}")
    print(f"{args.runs} dry runs, {failed} failed; {total} walks, {overruns} host overruns (apart); "
          f"{invalid} of {counted} other walks invalid = {rate:.1f} %: {dict(kinds)}")


if __name__ == "__main__":
    main()
