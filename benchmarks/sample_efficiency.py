"""Sample efficiency on the twin (active): best fitness after 100, 300, 1,000, 3,000 evaluations.

Methods: the paper's GA at pop 256, the GA at a hardware-sized pop 16, CMA-ES
(pycma's default population) and random search (pop 16), over seeds. Writes a
JSON of best-so-far curves, a Markdown table and a plot into --out.

Usage: .venv/bin/python benchmarks/sample_efficiency.py --budget 3000 --seeds 1 2 3 [--workers 2] [--out /tmp/se]
       .venv/bin/python benchmarks/sample_efficiency.py --budget 12800 --seeds 1 --methods ga256   # the paper's full run
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import make_optimizer
from hilgait.trials.parallel import make_evaluator
from hilgait.trials.plots import sample_efficiency_plot
from hilgait.trials.trial import TrialConfig

METHODS = {"ga256": ("ga", 256), "ga16": ("ga", 16), "cmaes": ("cmaes", None), "random": ("random", 16)}
CHECKPOINTS = (100, 300, 1000, 3000, 12800)


def best_so_far(kind: str, pop: int | None, seed: int, budget: int, evaluator, dim: int, mutation: float) -> list[float]:
    """Best fitness after each evaluation, up to ``budget`` (the last generation is cut at the budget)."""
    opt = make_optimizer(kind, dim, seed, pop or 4 + int(3 * math.log(dim)), generations=10**6, mutation=mutation)
    curve: list[float] = []
    best = -np.inf
    while len(curve) < budget:
        x = opt.ask()
        x = x[: budget - len(curve)] if len(x) > budget - len(curve) else x
        f = np.array([o.result.fitness for o in evaluator.evaluate(x)])
        for v in f:
            best = max(best, v)
            curve.append(float(best))
        if len(f) == opt.ask().shape[0]:
            opt.tell(x, f)
    return curve


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=3000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--mutation", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/sample_efficiency"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    dim = genome_length(morphology("active"))
    evaluator = make_evaluator("active", TrialConfig(), workers=args.workers)
    results_path = args.out / "curves.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    try:
        for method in args.methods:
            kind, pop = METHODS[method]
            for seed in args.seeds:
                key = f"{method}/s{seed}/b{args.budget}"
                if key in results:
                    continue
                t0 = time.perf_counter()
                results[key] = best_so_far(kind, pop, seed, args.budget, evaluator, dim, args.mutation)
                results_path.write_text(json.dumps(results))
                print(f"{key}: best {results[key][-1]:.2f} in {time.perf_counter() - t0:.0f} s", flush=True)
    finally:
        evaluator.close()
    checkpoints = [c for c in CHECKPOINTS if c <= args.budget]
    lines = ["| method | " + " | ".join(f"best @ {c}" for c in checkpoints) + " |", "|---" * (len(checkpoints) + 1) + "|"]
    curves = {}
    for method in args.methods:
        runs = np.array([results[f"{method}/s{s}/b{args.budget}"] for s in args.seeds])
        cells = [f"{runs[:, c - 1].mean():.1f} +/- {runs[:, c - 1].std():.1f}" for c in checkpoints]
        lines.append(f"| {method} ({len(args.seeds)} seeds) | " + " | ".join(cells) + " |")
        n = np.arange(1, args.budget + 1)
        curves[method] = (n, runs.mean(axis=0), runs.std(axis=0))
    table = "\n".join(lines)
    (args.out / "table.md").write_text(table + "\n")
    sample_efficiency_plot(curves, args.out / "sample_efficiency.png", "twin, active: best fitness so far")
    print(table)
    print(f"plot: {args.out / 'sample_efficiency.png'}")


if __name__ == "__main__":
    main()
