"""``hilgait study``: the paper's simulation experiment on the twin (Sec. 4.1, Table 3, Fig. 5).

3 morphologies x 9 runs (mutation p in {0.3, 0.5, 0.7} x 3 seeds) of the GA,
each a resumable session in ``<out>/<morphology>/p<p>-s<seed>``. The table
pools the individuals of every run's final generation (the paper's "mean and
standard deviation of the individuals in generation 50"), per morphology;
the plot pools each generation's individuals over the 9 runs.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from hilgait.commands.evolve import add_backend_flags, evolve
from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.journal import JOURNAL, Journal
from hilgait.trials.session import SessionSettings

STUDY_MORPHOLOGIES = ("active", "static", "nofoot")  # Table 3's column order
MUTATIONS = (0.3, 0.5, 0.7)
SEEDS = (1, 2, 3)
PAPER = {"active": (84.61, 6.47), "static": (47.47, 2.46), "nofoot": (67.69, 2.68)}  # Box2D, generation 50


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="the paper's experiment on the twin: 3 morphologies x 9 GA runs, Table 3 and Fig. 5")
    p.add_argument("--pop", type=int, default=256, help="population (default 256, the paper's)")
    p.add_argument("--gens", type=int, default=50, help="generations (default 50, the paper's)")
    p.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="seeds per mutation probability (default 1 2 3)")
    p.add_argument("--morphologies", nargs="+", default=list(STUDY_MORPHOLOGIES), choices=STUDY_MORPHOLOGIES)
    p.add_argument("--out", type=Path, default=None, help="study folder (default logs/<time>-study); run again to resume")
    add_backend_flags(p)
    p.set_defaults(func=run)


def run_folder(out: Path, morph: str, p: float, seed: int) -> Path:
    return out / morph / f"p{p}-s{seed}"


def run(args: argparse.Namespace) -> int:
    out = args.out or Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-study"
    runs = [(m, p, s) for m in args.morphologies for p in MUTATIONS for s in args.seeds]
    for i, (m, p, s) in enumerate(runs, 1):
        folder = run_folder(out, m, p, s)
        settings = SessionSettings(morphology=m, optimizer="ga", pop=args.pop, gens=args.gens, mutation=p, seed=s)
        if (folder / JOURNAL).exists():
            stored = SessionSettings.from_dict(Journal.open(folder).settings())
            if stored != settings:
                raise ValueError(f"{folder} was run with other settings ({stored}); use another --out")
            settings = None  # resume (a finished run just re-exports)
        print(f"[{i}/{len(runs)}] {m}, mutation {p}, seed {s} -> {folder}")
        evolve(folder, settings, args.workers, args.ray)
    table, curves = summarize(out, args.morphologies, args.seeds, args.gens)
    print(table)
    print(f"study folder: {out}\ntable: {out / 'study.md'}, {out / 'study.csv'}\nplot: {out / 'study.png'}")
    return 0


def summarize(out: Path, morphs: list[str], seeds: list[int], gens: int) -> tuple[str, dict]:
    """Write study.md, study.csv and study.png from the runs' journals; return the Markdown table."""
    from hilgait.trials.plots import study_plot

    names = ["fitness"] + [g.name for g in genes(morphology("active"))]
    stats: dict[str, dict[str, tuple[float, float]]] = {}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    best: dict[str, float] = {}
    for m in morphs:
        journals = [Journal.open(run_folder(out, m, p, s)) for p in MUTATIONS for s in seeds]
        last = gens - 1
        rows = [_generation_rows(j, last) for j in journals]
        fit = np.concatenate([r[0] for r in rows])
        genomes = np.vstack([r[1] for r in rows])
        morph_genes = [g.name for g in genes(morphology(m))]
        stats[m] = {"fitness": (float(fit.mean()), float(fit.std()))}
        stats[m].update({n: (float(genomes[:, i].mean()), float(genomes[:, i].std())) for i, n in enumerate(morph_genes)})
        best[m] = float(np.mean([j.best()["fitness"] for j in journals]))
        per_gen = [np.concatenate([j.generation_fitness(g) for j in journals]) for g in range(gens)]
        curves[m] = (np.array([f.mean() for f in per_gen]), np.array([f.std() for f in per_gen]))
    header = "| | " + " | ".join(f"{m} mean | {m} std" for m in morphs) + " |"
    lines = [header, "|---" * (2 * len(morphs) + 1) + "|"]
    for n in names:
        cells = [f"{stats[m][n][0]:.2f} | {stats[m][n][1]:.2f}" if n in stats[m] else "- | -" for m in morphs]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines.append("| best of run (mean of runs) | " + " | ".join(f"{best[m]:.2f} | " for m in morphs) + " |")
    lines.append("| paper fitness (Box2D) | " + " | ".join(f"{PAPER[m][0]:.2f} | {PAPER[m][1]:.2f}" for m in morphs) + " |")
    table = "\n".join(lines)
    (out / "study.md").write_text(f"# Study: generation {gens}, {len(MUTATIONS) * len(seeds)} runs per morphology\n\n{table}\n")
    with open(out / "study.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["morphology", "quantity", "mean", "std"])
        for m in morphs:
            w.writerows([m, n, *stats[m][n]] for n in names if n in stats[m])
            w.writerow([m, "best_of_run_mean", best[m], ""])
    study_plot(curves, out / "study.png", f"twin study: mean +/- std of {len(MUTATIONS) * len(seeds)} runs per morphology")
    return table, curves


def _generation_rows(journal: Journal, generation: int) -> tuple[np.ndarray, np.ndarray]:
    trials = journal.valid_trials(generation)
    slots = sorted(trials)
    return np.array([trials[s][1].fitness for s in slots]), np.vstack([trials[s][0] for s in slots])


