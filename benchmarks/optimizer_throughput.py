"""Evaluations per second on the twin: serial, a local pool of 2, Ray with 2 workers; scaling ratio.

Usage: .venv/bin/python benchmarks/optimizer_throughput.py [--evals 64] [--morphology active]
Full 12-period trials (the paper's), random genomes; worker start-up is timed separately.
Prints the machine's load average before and after: on a shared machine the rates mean little without it.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.trial.plan import TrialConfig
from hilgait.trials.evaluation.twin import PoolEvaluator, RayEvaluator, SerialEvaluator


def measure(name: str, make, genomes: np.ndarray) -> tuple[float, list]:
    t0 = time.perf_counter()
    evaluator = make()
    list(evaluator.evaluate(genomes[:2]))  # warm every worker's twin
    t1 = time.perf_counter()
    results = [o.result for o in evaluator.evaluate(genomes)]
    t2 = time.perf_counter()
    evaluator.close()
    rate = len(genomes) / (t2 - t1)
    print(f"{name:14s} start-up {t1 - t0:5.2f} s   {len(genomes)} evals in {t2 - t1:6.2f} s   {rate:6.2f} evals/s")
    return rate, results


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--evals", type=int, default=64)
    ap.add_argument("--morphology", default="active")
    args = ap.parse_args()
    config = TrialConfig()
    print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f} on {} cores".format(*os.getloadavg(), os.cpu_count()))
    genomes = np.random.default_rng(0).random((args.evals, genome_length(morphology(args.morphology))))
    r1, a = measure("serial (1)", lambda: SerialEvaluator(args.morphology, config), genomes)
    r2, b = measure("pool (2)", lambda: PoolEvaluator(args.morphology, config, workers=2), genomes)
    r3, c = measure("ray (2)", lambda: RayEvaluator(args.morphology, config, workers=2), genomes)
    print(f"scaling pool 2 / serial: {r2 / r1:.2f}x   ray 2 / serial: {r3 / r1:.2f}x   identical results: {a == b == c}")
    print("load average (1, 5, 15 min) after: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
