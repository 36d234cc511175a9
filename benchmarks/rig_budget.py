"""What a rig session can reach in 1, 2 and 4 hours: the best speed after that much simulated rig time.

Each trial costs the rig ``trial_s`` of wall time: the 1.5 s move, 14 s of
walking (2 warm-up + 12 scored periods) and ``overhead_s`` between trials
(torque on, verify, telemetry); thermal rests come on top and are left out
(state them when quoting). The trials themselves run on the twin, fast and in
parallel, with the optimizers a rig session would use: the paper's GA at
hardware populations and CMA-ES. Prints a table for docs/benchmarks.md.

    .venv/bin/python benchmarks/rig_budget.py [--seeds 1 2] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hilgait.trials.evaluation.twin import make_evaluator
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import run_session
from hilgait.trials.session.settings import SessionSettings

HOURS = (1, 2, 4)


def best_speed_curve(settings: SessionSettings, workers: int) -> np.ndarray:
    folder = Path(tempfile.mkdtemp()) / "s"
    journal = Journal.create(folder, settings)
    evaluator = make_evaluator(settings.morphology, settings.trial_config(), workers, None)
    try:
        run_session(journal, evaluator)
    finally:
        evaluator.close()
    speeds = np.array([r["speed"] if r["valid"] else -np.inf for r in journal.trial_rows()])
    return np.maximum.accumulate(speeds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--overhead-s", type=float, default=2.0)
    args = ap.parse_args()
    trial_s = 1.5 + 14.0 + args.overhead_s
    budget = [int(h * 3600 / trial_s) for h in HOURS]
    print(f"rig time per trial {trial_s:.1f} s -> trials in {HOURS} h: {budget}; load {os.getloadavg()}")
    plans = {"GA pop 16": ("ga", 16), "GA pop 24": ("ga", 24), "CMA-ES pop 12": ("cmaes", 12), "random": ("random", 24)}
    print(f"| optimizer | {' | '.join(f'best speed after {h} h (m/s)' for h in HOURS)} |")
    print("|---|" + "---|" * len(HOURS))
    for label, (kind, pop) in plans.items():
        rows = []
        for seed in args.seeds:
            start = time.monotonic()
            gens = -(-budget[-1] // pop)
            curve = best_speed_curve(SessionSettings(morphology=args.morphology, optimizer=kind, pop=pop, gens=gens, seed=seed), args.workers)
            rows.append([curve[n - 1] for n in budget])
            print(f"  ({label}, seed {seed}: {len(curve)} trials in {time.monotonic() - start:.0f} s)", flush=True)
        r = np.array(rows)
        cells = [f"{m:.3f} +/- {s:.3f}" if len(args.seeds) > 1 else f"{m:.3f}" for m, s in zip(r.mean(0), r.std(0))]
        print(f"| {label} | {' | '.join(cells)} |", flush=True)


if __name__ == "__main__":
    main()
