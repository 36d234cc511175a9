"""BayesOpt's cost per batch on one core: ask time and refit (tell) time at 50, 200 and 400 observations.

Usage: .venv/bin/python benchmarks/bo_ask_time.py [--dim 9] [--pop 4] [--prior-size 2000] [--asks 5] [--restarts R]

Drives ``BayesOpt`` through ask/tell on a noisy 9-d peak up to 400 observations (k = 4 per batch),
once with a 2,000-candidate prior and once without (2,000 uniform + 500 local candidates per ask).
At 50, 200 and 400 observations it prints the median time of ``--asks`` asks (each on a fresh
``restore`` of the state, since an ask is cached until the next tell), the restore time, the
median tell time (the MAP hyperparameter fit on the last 150 observations plus the posterior)
over the batches around that point, and the JSON size of the state. BLAS is pinned to one
thread before numpy loads. Prints the load average: on a shared machine the times mean little
without it. The goal: an ask <= 2 s at 400 observations (a rig trial is ~17.5 s).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from hilgait.optimizer import BayesOpt, Prior, restore  # noqa: E402

MARKS = (50, 200, 400)


def peak(x: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """f(x) = exp(-||x - c||^2 / (2 * 0.4^2))."""
    return np.exp(-((np.atleast_2d(x) - centre) ** 2).sum(axis=1) / (2 * 0.4**2))


def run(label: str, dim: int, pop: int, prior: Prior | None, asks: int, restarts: int) -> None:
    rng = np.random.default_rng(7)
    centre = rng.uniform(0.2, 0.8, dim)
    opt = BayesOpt(dim, np.random.default_rng(1), pop=pop, budget=MARKS[-1] + pop, prior=prior, restarts=restarts)
    tells: list[tuple[int, float]] = []
    print(f"\n{label}: dim {dim}, k {pop}, initial design {opt.initial}, random restarts per fit {restarts}")
    print(f"{'obs':>5} {'ask median':>11} {'ask max':>8} {'restore':>8} {'tell median':>12} {'state JSON':>11}")
    for mark in MARKS:
        while len(opt.y) < mark:
            x = opt.ask()
            y = peak(x, centre) + 0.05 * rng.standard_normal(len(x))
            t0 = time.perf_counter()
            opt.tell(x, y)
            tells.append((len(opt.y), time.perf_counter() - t0))
        state = json.loads(json.dumps(opt.state()))
        ask_times, restore_times = [], []
        for _ in range(asks):
            t0 = time.perf_counter()
            fresh = restore(state)
            t1 = time.perf_counter()
            fresh.ask()
            ask_times.append(time.perf_counter() - t1)
            restore_times.append(t1 - t0)
        near = [t for n, t in tells if mark - 5 * pop < n <= mark]
        size = len(json.dumps(opt.state()))
        ask, slowest, restored, told = statistics.median(ask_times), max(ask_times), statistics.median(restore_times), statistics.median(near)
        print(f"{mark:5d} {ask:10.3f}s {slowest:7.3f}s {restored:7.3f}s {told:11.3f}s {size / 1e3:9.0f} kB")
    if prior is not None:
        bare = len(json.dumps(opt.state(prior_arrays=False)))
        print(f"state without the prior's arrays (digest only): {bare / 1e3:.0f} kB; the prior alone: {len(json.dumps(prior.to_json())) / 1e3:.0f} kB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dim", type=int, default=9)
    ap.add_argument("--pop", type=int, default=4)
    ap.add_argument("--prior-size", type=int, default=2000)
    ap.add_argument("--asks", type=int, default=5)
    ap.add_argument("--restarts", type=int, default=None, help="random restarts per fit (default: BayesOpt's)")
    args = ap.parse_args()
    restarts = BayesOpt(1, np.random.default_rng(0)).restarts if args.restarts is None else args.restarts
    print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f} on {} cores".format(*os.getloadavg(), os.cpu_count()))
    centre = np.random.default_rng(7).uniform(0.2, 0.8, args.dim)
    genomes = np.random.default_rng(3).random((args.prior_size, args.dim))
    prior = Prior(genomes, 0.8 * peak(genomes, np.clip(centre + 0.05, 0, 1)) - 1.0, source="benchmark: a shifted, scaled peak")
    run(f"with a {args.prior_size}-candidate prior", args.dim, args.pop, prior, args.asks, restarts)
    run("without a prior", args.dim, args.pop, None, args.asks, restarts)
    print("\nload average (1, 5, 15 min) after: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
