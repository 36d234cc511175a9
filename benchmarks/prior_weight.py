"""bo with the twin's prior at full weight (before issue 22) vs its weight learned, on the soft reality rig (docs/benchmarks.md).

The setting of ``rig_efficiency.py`` at a small budget: the soft reality rig
(``examples/reality/soft.toml``), active ankle, batches of 4, the default
twin's prior over a Latin-hypercube candidate set (``--candidates``; the
session's default is 2,000, 400 here to stay within minutes on one core),
3 seeds, 30 rig trials. "full" is ``BayesOpt(learn_weight=False)``: the
prior at weight 1 and the old initial design (the prior's best 4), exactly
the optimizer of a state saved before the weight; "learned" is today's
default. ``--twin`` takes another twin for the prior (e.g. the one fitted to
this rig by ``rig_efficiency.py``). At every batch boundary the claimed best (``BayesOpt.best``) is
walked 5 times on the rig (trial numbers of their own, the same five for
every gait, cached per genome), as in ``rig_efficiency.py``.

    .venv/bin/python benchmarks/prior_weight.py --seeds 1 2 3 --budget 30
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from rig_efficiency import RESULTS, REWALK_TRIAL0, at, reality, stopped_by_stall_watch
from threadpoolctl import threadpool_limits

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import Prior
from hilgait.optimizer.bo import BayesOpt
from hilgait.sim_twin.evaluate import RealityEvaluator
from hilgait.sim_twin.fit import LoggedReality
from hilgait.sim_twin.physics import load_physics, physics_setting
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.prior import twin_prior
from hilgait.trials.session.settings import SessionSettings

PRIOR_SEED = 7
REWALKS = 5  # this table's re-walks of each claim (rig_efficiency.py's first-half-hour grid uses 3)


def twin_prior_of(twin: Path | None, morph: str, candidates: int, out: Path) -> Prior:
    """A twin's fitness (the default twin, or a twin.toml) over ``candidates`` Latin-hypercube genomes (cached as JSON in ``out``)."""
    path = out / f"prior-{'default' if twin is None else twin.stem}-{morph}-{candidates}.json"
    if path.exists():
        return Prior.from_json(json.loads(path.read_text()))
    physics = {} if twin is None else physics_setting(load_physics(twin))
    settings = SessionSettings(morphology=morph, optimizer="bo", prior="twin", seed=PRIOR_SEED, prior_candidates=candidates, twin_physics=physics)
    prior = twin_prior(settings, workers=1, show=False)
    path.write_text(json.dumps(prior.to_json()))
    return prior


def run(learn: bool, seed: int, rig: str, morph: str, prior: Prior, budget: int, cache: dict) -> dict[str, Any]:
    config = TrialConfig()
    physics = reality(rig)
    dim = genome_length(morphology(morph))
    opt = BayesOpt(dim, np.random.default_rng(seed), pop=4, budget=budget, prior=prior, learn_weight=learn)
    walker = LoggedReality(morph, config, physics, first_trial=seed * 100_000 + 1)
    checker = RealityEvaluator(morph, config, physics)
    curve, walked = [], 0
    try:
        while not opt.stop():
            x = opt.ask()
            told = np.empty(len(x))
            for i, g in enumerate(x):
                outcome = walker.walk(g)
                assert outcome.result is not None and outcome.log is not None
                told[i] = math.nan if stopped_by_stall_watch(outcome.log) else outcome.result.fitness
            walked += len(x)
            opt.tell(x, told)
            genome, estimate = opt.best()
            key = tuple(genome.tolist())
            if key not in cache:
                walks = [checker(genome, REWALK_TRIAL0 + k) for k in range(REWALKS)]
                cache[key] = {"speed": float(np.mean([w.speed for w in walks])), "fitness": float(np.mean([w.fitness for w in walks]))}
            curve.append({"trials": walked, "claimed_fitness": estimate, **cache[key], "weight": opt.prior_weight,
                          "spearman": opt.prior_rank_correlation()})
    finally:
        walker.close()
        checker.close()
    return {"learn": learn, "seed": seed, "curve": curve}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--budget", type=int, default=30)
    ap.add_argument("--candidates", type=int, default=400)
    ap.add_argument("--rig", default="soft")
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--twin", type=Path, help="the prior's twin.toml (default: the default twin), e.g. results/rig_efficiency/fitted-soft-active.toml")
    ap.add_argument("--out", type=Path, default=RESULTS / "prior_weight")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / ("runs.json" if args.twin is None else f"runs-{args.twin.stem}.json")
    results: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    started = time.process_time()
    with threadpool_limits(1):
        prior = twin_prior_of(args.twin, args.morphology, args.candidates, args.out)
        cache: dict = {}
        for seed in args.seeds:
            for learn in (False, True):
                name = f"{'learned' if learn else 'full'}/{seed}"
                if name not in results:
                    results[name] = run(learn, seed, args.rig, args.morphology, prior, args.budget, cache)
                    path.write_text(json.dumps(results, indent=0) + "\n")
                c = results[name]["curve"]
                print(name, [f"{at(c, k):.3f}" for k in (10, 20, 30)], f"weight {c[-1]['weight']:.2f}", flush=True)
    marks = (10, 20, 30)
    print("| prior | " + " | ".join(f"@{k}" for k in marks) + " | weight @30 (each seed) | Spearman @30 |")
    print("|---" * (len(marks) + 3) + "|")
    for label in ("full", "learned"):
        rs = [results[f"{label}/{s}"] for s in args.seeds]
        cells = []
        for k in marks:
            v = np.array([at(r["curve"], k) for r in rs])
            cells.append(f"{np.median(v):.3f} ({v.min():.2f}-{v.max():.2f})")
        w = ", ".join(f"{r['curve'][-1]['weight']:.2f}" for r in rs)
        rho = ", ".join(f"{r['curve'][-1]['spearman']:.2f}" for r in rs)
        print(f"| {label} | " + " | ".join(cells) + f" | {w} | {rho} |")
    print(f"CPU {(time.process_time() - started) / 60:.1f} min in this process")


if __name__ == "__main__":
    main()
