"""Dry-run numbers: control-tick lateness during full-length trials and trials per hour.

Runs a short on-robot session (default 4 trials of 2 warm-up + 12 scored
periods, 1.5 s moves) through the real driver, encoder reader, tracker, filter
and asyncio runner against the virtual rig, in real time, and prints the 100 Hz
control tick's lateness (p50/p99 over every tick) and the trials per hour
including everything between trials. Prints the load average too: the machine
is shared. Numbers go to docs/benchmarks.md; nothing is asserted.

    .venv/bin/python benchmarks/dry_run.py [--trials 4] [--morphology active]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hilgait.trials.app.onrobot import run_rig_session, start_session
from hilgait.trials.app.rigs import open_dry_run
from hilgait.trials.session.config import parse_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--morphology", default="active")
    args = ap.parse_args()
    cfg = parse_config({"rig": {"robot": "dynamixel", "morphology": args.morphology, "port": "virtual"},
                        "session": {"optimizer": "random", "pop": args.trials, "gens": 1, "reference_every": 0}})
    folder = Path(tempfile.mkdtemp()) / "bench"
    journal = start_session(folder, cfg)
    print(f"load average before: {os.getloadavg()}")
    with open_dry_run(args.morphology) as rig:
        start = time.monotonic()
        run_rig_session(journal, rig, cfg, live=False)
        took = time.monotonic() - start
    print(f"load average after:  {os.getloadavg()}")
    rows = journal.trial_rows()
    p50 = np.array([r["extra"]["tick_lateness_p50_ms"] for r in rows])
    p99 = np.array([r["extra"]["tick_lateness_p99_ms"] for r in rows])
    valid = sum(r["valid"] for r in rows)
    print(f"{len(rows)} trials ({valid} valid), {took:.1f} s: {3600 * len(rows) / took:.0f} trials per hour (15.5 s of walking each)")
    print(f"control tick lateness per trial, ms: p50 {np.round(p50, 2).tolist()}  p99 {np.round(p99, 2).tolist()}")
    print(f"median over trials: p50 {np.median(p50):.2f} ms, p99 {np.median(p99):.2f} ms")
    for r in rows:
        if not r["valid"]:
            print(f"invalid trial {r['id']}: {r['reason']}")


if __name__ == "__main__":
    main()
