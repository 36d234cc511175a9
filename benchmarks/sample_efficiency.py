"""Sample efficiency on the twin (active): best fitness after 100, 300, 1,000, 3,000 (12,800) evaluations.

Methods: the paper's GA at pop 256, the GA at a hardware-sized pop 16, CMA-ES
(pycma's default population) and random search (pop 16), over seeds. Each run's
best-so-far curve and the optimizer state after its last full generation go to
--out/curves.json, so a later call with a larger --budget extends a run without
repeating evaluations (the twin is deterministic, so the extension is exact), and
a call with a smaller budget reuses the prefix. Writes a Markdown table (each cell
over the seeds whose run reached that checkpoint) and a plot into --out.

Usage: .venv/bin/python benchmarks/sample_efficiency.py --budget 1000 --seeds 1 2 3 [--workers 2] [--out /tmp/se]
       .venv/bin/python benchmarks/sample_efficiency.py --budget 3000 --seeds 1        # extends seed 1
       .venv/bin/python benchmarks/sample_efficiency.py --budget 12800 --seeds 1 --methods ga256   # the paper's full run
       .venv/bin/python benchmarks/sample_efficiency.py --report-only [--out /tmp/se]  # table and plot of what ran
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
from hilgait.optimizer import make_optimizer, restore
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.plots import sample_efficiency_plot
from hilgait.trials.evaluation.twin import make_evaluator

METHODS = {"ga256": ("ga", 256), "ga16": ("ga", 16), "cmaes": ("cmaes", None), "random": ("random", 16)}
CHECKPOINTS = (100, 300, 1000, 3000, 12800)


def extend(run: dict | None, kind: str, pop: int | None, seed: int, budget: int, evaluator, dim: int, mutation: float) -> dict:
    """Run (or continue ``run``) to ``budget`` evaluations: {"curve": best so far after each evaluation,
    "told": evaluations up to the last full generation, "state": the optimizer's state there}.
    The last generation is cut at the budget and not told (its evaluations still count)."""
    if run is None:
        opt = make_optimizer(kind, dim, seed, pop or 4 + int(3 * math.log(dim)), generations=10**6, mutation=mutation)
        curve: list[float] = []
    else:
        opt, curve = restore(run["state"]), list(run["curve"][: run["told"]])
    told, state = len(curve), opt.state()
    best = curve[-1] if curve else -np.inf
    while len(curve) < budget:
        x = opt.ask()[: budget - len(curve)]
        f = np.array([o.result.fitness for o in evaluator.evaluate(x)])
        for v in f:
            best = max(best, float(v))
            curve.append(best)
        if len(x) == opt.ask().shape[0]:
            opt.tell(x, f)
            told, state = len(curve), opt.state()
    return {"curve": curve, "told": told, "state": state}


def report(results: dict, methods: list[str], out: Path) -> str:
    """Markdown table (mean +/- std over the seeds that reached each checkpoint) and the plot."""
    longest = max((len(r["curve"]) for r in results.values()), default=0)
    checkpoints = [c for c in CHECKPOINTS if c <= longest]
    lines = ["| method | " + " | ".join(f"best @ {c:,}" for c in checkpoints) + " |", "|---" * (len(checkpoints) + 1) + "|"]
    curves = {}
    for method in methods:
        runs = [r["curve"] for k, r in sorted(results.items()) if k.split("/")[0] == method]
        if not runs:
            continue
        cells = []
        for c in checkpoints:
            v = np.array([r[c - 1] for r in runs if len(r) >= c])
            cells.append("" if v.size == 0 else f"{v.mean():.1f}" + (f" +/- {v.std():.1f} (n={v.size})" if v.size > 1 else " (n=1)"))
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
        # one curve per method: the mean over all seeds while they all ran, then the longest run alone
        n_common, tail = min(len(r) for r in runs), max(runs, key=len)
        common = np.array([r[:n_common] for r in runs])
        mean = np.concatenate([common.mean(axis=0), tail[n_common:]])
        std = np.concatenate([common.std(axis=0), np.zeros(len(tail) - n_common)])
        label = f"{method} ({len(runs)} seeds" + (f" to {n_common:,}, 1 to {len(tail):,})" if len(tail) > n_common else ")")
        curves[label] = (np.arange(1, len(tail) + 1), mean, std)
    table = "\n".join(lines)
    (out / "table.md").write_text(table + "\n")
    sample_efficiency_plot(curves, out / "sample_efficiency.png", "twin, active: best fitness so far")
    return table


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=3000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--mutation", type=float, default=0.5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/sample_efficiency"))
    ap.add_argument("--report-only", action="store_true", help="no new evaluations: table and plot of curves.json")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "curves.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    stale = [k for k, v in results.items() if not (isinstance(v, dict) and "curve" in v)]
    if stale:
        print(f"ignoring {len(stale)} entries of an older format in {results_path}: {', '.join(stale)}")
        results = {k: v for k, v in results.items() if k not in stale}
    if not args.report_only:
        dim = genome_length(morphology("active"))
        evaluator = make_evaluator("active", TrialConfig(), workers=args.workers)
        try:
            for method in args.methods:
                kind, pop = METHODS[method]
                for seed in args.seeds:
                    key = f"{method}/s{seed}"
                    if key in results and len(results[key]["curve"]) >= args.budget:
                        continue
                    t0, start = time.perf_counter(), len(results.get(key, {}).get("curve", []))
                    results[key] = extend(results.get(key), kind, pop, seed, args.budget, evaluator, dim, args.mutation)
                    results_path.write_text(json.dumps(results))
                    dt = time.perf_counter() - t0
                    print(f"{key}: {start} -> {args.budget} evals, best {results[key]['curve'][-1]:.2f}, {dt:.0f} s", flush=True)
        finally:
            evaluator.close()
    print(report(results, [m for m in METHODS if m in args.methods], args.out))
    print(f"plot: {args.out / 'sample_efficiency.png'}")


if __name__ == "__main__":
    main()
