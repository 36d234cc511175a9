"""The journal's query times on a night's session (800 trials), without and with per-trial logs.

Two journals of the same 800 trials (24 trials x 34 generations, the default
trial of 2 warm-up + 12 scored periods at 100 Hz): one as before trial logs
(``extra`` holds the runner's measurements), one where every trial carries
its per-tick log (a sidecar ``logs/trial-<id>.npz`` per trial, named in
``extra``). Times ``trial_rows()``, ``best()`` and ``valid_trials(g)`` (every
generation, as a resume does), median of repeats, and the sizes on disk.

    .venv/bin/python benchmarks/journal_queries.py [--trials 800] [--repeats 20]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome, genome_length
from hilgait.morphology import morphology
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.outcome import Outcome
from hilgait.trial.plan import TrialConfig
from hilgait.trial.runner import TrialRunner
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.settings import on_robot_defaults

POP = 24


def a_trial(config: TrialConfig) -> tuple[Outcome, object]:
    """One default trial on the twin through the runner: its outcome, extra measurements and log."""
    m = morphology("active")
    g = default_genome(m)
    twin = TwinRobot(m)
    twin.reset(joint_trajectory(g, m, np.zeros(1), config.timing).q[0])
    with twin:
        outcome, log = asyncio.run(TrialRunner(twin, twin.odometer, config, move_s=0.2).run(g))
    twin.close()
    return replace(outcome, extra=log.summary()), log.record


def build(folder: Path, trials: int, outcome: Outcome, record: object | None) -> float:
    settings = on_robot_defaults().with_values(morphology="active", pop=POP, gens=trials // POP + 1)
    rng = np.random.default_rng(1)
    dim = genome_length(morphology("active"))
    t = time.perf_counter()
    with Journal.create(folder, settings) as journal:
        for i in range(trials):
            r = replace(outcome.result, fitness=float(rng.normal(50, 10)))  # type: ignore[arg-type]
            journal.add_trial(i // POP, i % POP, rng.random(dim), replace(outcome, result=r, log=record))
    return time.perf_counter() - t


def timed(fn, repeats: int) -> float:  # noqa: ANN001
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def size(folder: Path, pattern: str) -> int:
    return sum(p.stat().st_size for p in folder.glob(pattern) if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=800)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    config = TrialConfig()
    outcome, record = a_trial(config)
    print(f"journal queries, {args.trials} trials ({POP} a generation), median of {args.repeats}")
    print("| journal | add_trial total (s) | trial_rows (ms) | best (ms) | valid_trials, all generations (ms) | journal.sqlite (MB) | logs/ (MB) "
          "| log per trial (kB) |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folders = {label: Path(tmp) / label.replace(" ", "_") for label in ("before logs", "with logs")}
        build_s = {label: build(folders[label], args.trials, outcome, rec) for label, rec in (("before logs", None), ("with logs", record))}
        gens = args.trials // POP + 1
        journals = {label: Journal.open(f) for label, f in folders.items()}
        times: dict[str, list[float]] = {label: [] for label in folders}
        for _ in range(3):  # interleaved, after a warm-up pass: neither journal gets the cold cache
            for label, j in journals.items():
                times[label] = [
                    timed(j.trial_rows, args.repeats), timed(j.best, args.repeats),
                    timed(lambda j=j: [j.valid_trials(g) for g in range(gens)], args.repeats),
                ]
        for label, folder in folders.items():
            journals[label].close()
            rows, best, valid = times[label]
            db = size(folder, "journal.sqlite*") / 1e6
            logs = size(folder / "logs", "*.npz") if (folder / "logs").is_dir() else 0
            per = logs / args.trials / 1e3
            print(f"| {label} | {build_s[label]:.1f} | {rows * 1e3:.1f} | {best * 1e3:.2f} | {valid * 1e3:.1f} | {db:.2f} | {logs / 1e6:.1f} | {per:.1f} |")

if __name__ == "__main__":
    main()
