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

``--peak``: the same question on tests/test_bo.py's 6-d peak (height 1, noise sd 0.05, batches of 4, seeds 0-2, 60
trials; seconds a run), with priors that are right far from the peak and wrong near it (the outside rig's fitted
twin: its weight ~1 while it misranks the gaits bo walks, issue 22): ``displaced`` (the peak's shape, its top 0.25
away), ``shuffled-top`` (the truth, its values above 0.5 shuffled among those candidates), ``noisy`` (the truth
plus independent noise of sd 0.15 per candidate), against good ones (``perfect``: the truth; ``minus3``: the truth
- 3) and a useless one (``corner``), each with the weight by marginal likelihood (``ml``: before, ``loo_weight``
off) and by leave-one-out likelihood (``loo``: now). The claim's true value at 10 / 20 / 30 / 40 / 60 trials.

    nice -n 10 .venv/bin/python benchmarks/prior_weight.py --peak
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


CENTRE = np.array([0.3, 0.7, 0.45, 0.6, 0.25, 0.55])  # tests/test_bo.py's peak
PEAK_MARKS = (10, 20, 30, 40, 60)


def peak(x: np.ndarray) -> np.ndarray:
    """A 6-d peak of height 1: f(x) = exp(-||x - c||^2 / (2 * 0.35^2)) (tests/test_bo.py's)."""
    return np.exp(-((np.atleast_2d(x) - CENTRE) ** 2).sum(axis=1) / (2 * 0.35**2))


def peak_prior(kind: str, seed: int) -> Prior | None:
    """The synthetic priors of ``--peak`` (the module docstring): 2,000 uniform candidates (the corner: 400 in [0, 0.3]^6)."""
    g = np.random.default_rng(50 + seed).random((2000, 6))
    f = peak(g)
    if kind == "none":
        return None
    if kind == "minus3":
        f = f - 3.0
    elif kind == "displaced":
        u = np.random.default_rng(80 + seed).standard_normal(6)
        f = peak(g - 0.25 * u / np.linalg.norm(u))
    elif kind == "shuffled-top":
        top = np.flatnonzero(f > 0.5)
        f[top] = f[top][np.random.default_rng(70 + seed).permutation(len(top))]
    elif kind == "noisy":
        f = f + 0.15 * np.random.default_rng(90 + seed).standard_normal(len(f))
    elif kind == "corner":
        g = 0.3 * np.random.default_rng(50 + seed).random((400, 6))
        f = peak(g)[np.random.default_rng(70 + seed).permutation(400)]
    elif kind != "perfect":
        raise ValueError(f"unknown peak prior {kind!r}")
    return Prior(g, f, source=kind)


def peak_run(kind: str, loo: bool, seed: int, budget: int) -> dict[str, Any]:
    """bo on the peak with ``kind``'s prior (the weight by LOO likelihood or, ``loo=False``, by marginal likelihood)."""
    prior = peak_prior(kind, seed)
    noise = np.random.default_rng(100 + seed)
    bo = BayesOpt(6, np.random.default_rng(seed), pop=4, budget=budget, prior=prior)
    bo.loo_weight = bo.loo_weight and loo  # off: the optimizer of a state saved before (fresh candidates, the ML weight)
    cpu, curve = time.process_time(), []
    while not bo.stop():
        x = bo.ask()
        bo.tell(x, peak(x) + 0.05 * noise.standard_normal(len(x)))
        curve.append({"trials": bo.trials, "true": float(peak(bo.best()[0])[0]), "weight": bo.prior_weight,
                      "rho": bo.prior_rank_correlation(), "explored": bo.explored})
    return {"curve": curve, "best_walked": float(peak(bo.X).max()), "cpu_s": time.process_time() - cpu}


def peak_main(args: argparse.Namespace) -> None:
    path = args.out / "peak.json"
    results: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}
    kinds = args.priors.split(",")
    for kind in kinds:
        for loo in ((True,) if kind == "none" else (False, True)):
            for seed in args.seeds:
                name = f"{kind}/{'loo' if loo else 'ml'}/{seed}"
                if name not in results:
                    with threadpool_limits(1):
                        results[name] = peak_run(kind, loo, seed, args.budget)
                    path.write_text(json.dumps(results, indent=0) + "\n")
                r = results[name]
                print(name, [f"{at(r['curve'], k, 'true'):.2f}" for k in PEAK_MARKS], f"a {r['curve'][-1]['weight']}",
                      f"cpu {r['cpu_s']:.1f}", flush=True)
    print("| prior | weight by | " + " | ".join(f"@{k}" for k in PEAK_MARKS) + " | weight a @60 (each seed) | best walked @60 |")
    print("|---" * (len(PEAK_MARKS) + 4) + "|")
    for kind in kinds:
        for loo in ((True,) if kind == "none" else (False, True)):
            rs = [results[f"{kind}/{'loo' if loo else 'ml'}/{s}"] for s in args.seeds]
            cells = [" / ".join(f"{at(r['curve'], k, 'true'):.2f}" for r in rs) for k in PEAK_MARKS]
            w = "-" if kind == "none" else ", ".join(f"{r['curve'][-1]['weight']:.2f}" for r in rs)
            walked = " / ".join(f"{r['best_walked']:.2f}" for r in rs)
            print(f"| {kind} | {'-' if kind == 'none' else 'LOO' if loo else 'ML'} | " + " | ".join(cells) + f" | {w} | {walked} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--peak", action="store_true", help="the synthetic 6-d peak instead of the rig (the module docstring)")
    ap.add_argument("--priors", default="none,perfect,minus3,displaced,shuffled-top,noisy,corner", help="--peak's priors")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="default 1 2 3 (--peak: 0 1 2)")
    ap.add_argument("--budget", type=int, default=None, help="default 30 (--peak: 60)")
    ap.add_argument("--candidates", type=int, default=400)
    ap.add_argument("--rig", default="soft")
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--twin", type=Path, help="the prior's twin.toml (default: the default twin), e.g. results/rig_efficiency/fitted-soft-active.toml")
    ap.add_argument("--out", type=Path, default=RESULTS / "prior_weight")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    args.seeds = args.seeds or ([0, 1, 2] if args.peak else [1, 2, 3])
    args.budget = args.budget or (60 if args.peak else 30)
    if args.peak:
        peak_main(args)
        return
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
