"""Same seed, same journal: ``hilgait dry-run`` run twice (or more) on simulated time, optionally beside CPU hogs.

Each run is the real CLI in its own process (``--faults`` with dropped and
corrupt replies and lost frames, so the seeded fault streams matter). The
journals are compared table by table without their wall-clock fields
(``wall_time``; ``log_bytes``, which holds the folder's name) and the trial
logs array by array; prints which differ, the wall time of each run and the
load average. ``--hogs N`` runs N ``while True: pass`` processes throughout
(started first, ended last). Nothing is asserted: the numbers go to
docs/benchmarks.md (tests/test_dry_run.py asserts the same in one process).

    .venv/bin/python benchmarks/dry_run_determinism.py [--runs 2] [--hogs 2] [--pop 4] [--gens 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def dump(folder: Path) -> dict[str, Any]:
    """Every journal table without its wall-clock fields, and every trial log (header without its folder, arrays)."""
    db = sqlite3.connect(folder / "journal.sqlite")
    out: dict[str, Any] = {}
    for (table,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"):
        cur = db.execute(f"SELECT * FROM {table}")  # noqa: S608 (names from sqlite_master)
        cols = [d[0] for d in cur.description]
        rows = []
        for values in cur.fetchall():
            row = dict(zip(cols, values))
            row.pop("wall_time", None)
            if row.get("extra"):
                row["extra"] = {k: v for k, v in json.loads(row["extra"]).items() if k != "log_bytes"}
            rows.append(row)
        out[table] = json.dumps(rows, sort_keys=True)  # as text: NaN equals NaN
    db.close()
    for path in sorted((folder / "logs").glob("*.npz")):
        with np.load(path) as npz:
            header = json.loads(str(npz["header"]))
            header["source"].pop("session")
            out[f"log {path.name}"] = (header, {k: npz[k].tobytes() for k in npz.files if k != "header"})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--hogs", type=int, default=0, help="CPU-bound processes running beside the dry runs")
    ap.add_argument("--pop", type=int, default=4)
    ap.add_argument("--gens", type=int, default=2)
    ap.add_argument("--faults", default="drop=0.02,corrupt=0.02,lost_frames=0.1,seed=7")
    args = ap.parse_args()
    base = Path(tempfile.mkdtemp())
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hogs)]
    try:
        time.sleep(1.0 if hogs else 0.0)
        print(f"{args.hogs} CPU hogs; load average before: {os.getloadavg()}")
        dumps = []
        for k in range(args.runs):
            out = base / f"run{k}"
            argv = [sys.executable, "-m", "hilgait", "dry-run", "--pop", str(args.pop), "--gens", str(args.gens), "--periods", "4",
                    "--faults", args.faults, "--no-live", "--out", str(out)]
            start = time.monotonic()
            proc = subprocess.run(argv, capture_output=True, text=True)
            took = time.monotonic() - start
            print(f"run {k}: exit {proc.returncode}, {took:.1f} s wall, load average {os.getloadavg()[0]:.2f}"
                  + ("" if proc.returncode == 0 else f": {proc.stderr.strip().splitlines()[-1]}"))
            dumps.append(dump(out))
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    first = dumps[0]
    for k, other in enumerate(dumps[1:], start=1):
        differ = sorted(t for t in first.keys() | other.keys() if first.get(t) != other.get(t))
        trials, states = len(json.loads(first["trials"])), len(json.loads(first["states"]))
        print(f"run {k} vs run 0: {trials} trial rows, {states} optimizer states, "
              f"{sum(1 for t in first if t.startswith('log '))} trial logs: " + ("identical" if not differ else f"DIFFER in {differ}"))


if __name__ == "__main__":
    main()
