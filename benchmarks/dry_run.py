"""Dry-run numbers: wall time against simulated time, control-tick lateness and trials per hour.

Runs a short on-robot session (default 4 trials of 2 warm-up + 12 scored
periods, 1.5 s moves) through the real driver, encoder reader, tracker, filter
and asyncio runner against the virtual rig: by default in process on simulated
time (prints the simulated time walked, the wall and CPU time it took and
their ratio: how much faster than real time), or ``--realtime`` on the rig
process's ptys (prints the 100 Hz tick's lateness, p50/p99 over every tick).
Prints the load average too: the machine is shared. Numbers go to
docs/benchmarks.md; nothing is asserted.

    .venv/bin/python benchmarks/dry_run.py [--trials 4] [--periods 12] [--rewalk 3] [--morphology active] [--realtime]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.trials.app.hardware import open_dry_run
from hilgait.trials.app.onrobot import run_rig_session, start_session
from hilgait.trials.session.config import parse_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--periods", type=int, default=12, help="scored gait periods per trial (2 warm-up periods before them)")
    ap.add_argument("--rewalk", type=int, default=3, help="re-walks of each of the top 3 at the end (0: none)")
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--realtime", action="store_true", help="the rig process on ptys, in wall time")
    args = ap.parse_args()
    cfg = parse_config({"rig": {"robot": "dynamixel", "morphology": args.morphology, "port": "virtual"},
                        "session": {"optimizer": "random", "pop": args.trials, "gens": 1, "reference_every": 0, "reevaluate_elite": False,
                                    "periods": args.periods, "rewalk": args.rewalk}})
    folder = Path(tempfile.mkdtemp()) / "bench"
    journal = start_session(folder, cfg)
    print(f"load average before: {os.getloadavg()}")
    with open_dry_run(args.morphology, realtime=args.realtime) as rig:
        start, cpu = time.monotonic(), time.process_time()
        run_rig_session(journal, rig, cfg, live=False)
        took, cpu = time.monotonic() - start, time.process_time() - cpu
        simulated = rig.handle.clock.now() if isinstance(rig.handle, SimRig) else None
    print(f"load average after:  {os.getloadavg()}")
    rows = journal.trial_rows()
    valid = sum(r["valid"] for r in rows)
    print(f"{len(rows)} trials ({valid} valid), {took:.1f} s wall, {cpu:.1f} s CPU of this process: {3600 * len(rows) / took:.0f} trials per hour")
    if simulated is not None:
        print(f"simulated time {simulated:.1f} s: {simulated / took:.2f}x real time on the wall clock, {simulated / cpu:.2f}x per CPU second (one core)")
    p50 = np.array([r["extra"]["tick_lateness_p50_ms"] for r in rows])
    p99 = np.array([r["extra"]["tick_lateness_p99_ms"] for r in rows])
    print(f"control tick lateness per trial, ms: p50 {np.round(p50, 2).tolist()}  p99 {np.round(p99, 2).tolist()}")
    print(f"median over trials: p50 {np.median(p50):.2f} ms, p99 {np.median(p99):.2f} ms")
    for r in rows:
        if not r["valid"]:
            print(f"invalid trial {r['id']}: {r['reason']}")


if __name__ == "__main__":
    main()
