"""The paper's experiment on the twin: 3 morphologies x 3 mutation probabilities x 3 seeds, Table 3 and Fig. 5."""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.sim_twin.physics import describe_physics, physics_from_setting
from hilgait.trials.app.physics_files import with_twin_file
from hilgait.trials.app.plots import study_plot
from hilgait.trials.app.session import SessionSpec, launch
from hilgait.trials.session.journal import JOURNAL, Journal
from hilgait.trials.session.settings import SessionSettings

STUDY_MORPHOLOGIES = ("active", "static", "nofoot")  # Table 3's column order
MUTATIONS = (0.3, 0.5, 0.7)
SEEDS = (1, 2, 3)
PAPER = {"active": (84.61, 6.47), "static": (47.47, 2.46), "nofoot": (67.69, 2.68)}  # Box2D, generation 50


def run_folder(out: Path, morph: str, p: float, seed: int) -> Path:
    return out / morph / f"p{p}-s{seed}"


def twin_files(twin: Path | str | Sequence[str] | None, morphs: Sequence[str]) -> dict[str, Path | None]:
    """Each morphology's twin file from ``--twin``: one FILE for all, or ``MORPH=FILE`` for each (a fit, and its ensemble,
    sees one morphology); refused when a mapping leaves a studied morphology out or names one twice or one not studied."""
    if twin is None:
        return {m: None for m in morphs}
    given = [str(twin)] if isinstance(twin, (str, Path)) else [str(t) for t in twin]
    if len(given) == 1 and "=" not in given[0]:
        return {m: Path(given[0]) for m in morphs}
    out: dict[str, Path | None] = {}
    for item in given:
        name, eq, file = item.partition("=")
        if not eq or not file:
            raise UserError(f"--twin {item}: give MORPH=FILE for each morphology (or one FILE for all)", f"e.g. --twin {morphs[0]}={morphs[0]}.toml")
        if name not in morphs:
            raise UserError(f"--twin {item}: {name!r} is not one of the studied morphologies ({', '.join(morphs)})")
        if name in out:
            raise UserError(f"--twin {item}: {name} is given twice", "give one twin (or ensemble) file per morphology")
        out[name] = Path(file)
    missing = [m for m in morphs if m not in out]
    if missing:
        raise UserError(f"--twin: no twin for {', '.join(missing)}", f"give {missing[0]}=FILE too (or drop it from --morphologies)")
    return out


def run_study(
    out: Path | None, morphs: list[str], seeds: list[int], pop: int, gens: int, workers: int | None, ray: str | None,
    twin: Path | str | Sequence[str] | None = None,
) -> int:
    """Run (or resume) every run of the study on the twin (``twin``: a physics file for all, or ``MORPH=FILE`` per morphology;
    default the default twin), then write its table and plot.

    A run folder walked on another twin's physics is another session: refused, not resumed.
    """
    out = out or Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-study"
    files = twin_files(twin, morphs)
    # read (and checked for its robot) once, before any run
    physics = {m: with_twin_file(SessionSettings(), files[m], "--twin", morphologies=[m]).twin_physics for m in morphs}
    runs = [(m, p, s) for m in morphs for p in MUTATIONS for s in seeds]
    for i, (m, p, s) in enumerate(runs, 1):
        folder = run_folder(out, m, p, s)
        settings = SessionSettings(morphology=m, optimizer="ga", pop=pop, gens=gens, mutation=p, seed=s, twin_physics=physics[m])
        if (folder / JOURNAL).exists():  # resumed (a finished run just re-exports), if it is this run
            spec = SessionSpec.resume(folder, workers=workers, ray=ray)
            _check_same_run(spec, settings, files[m])
        else:
            spec = SessionSpec.twin({}, None, folder, workers, ray, base=settings)
        print(f"[{i}/{len(runs)}] {m}, mutation {p}, seed {s} -> {folder}")
        launch(spec, live=False)
    table, curves = summarize(out, morphs, seeds, gens)
    print(table)
    print(f"study folder: {out}\ntable: {out / 'study.md'}, {out / 'study.csv'}\nplot: {out / 'study.png'}")
    return 0


def _check_same_run(spec: SessionSpec, settings: SessionSettings, twin: Path | None) -> None:
    """A run folder walked on another twin's physics, or with other settings, is another session: refused, not resumed."""
    stored, folder = spec.settings, spec.folder
    problem = None
    if stored.twin_physics != settings.twin_physics:
        ran = describe_physics(physics_from_setting(stored.twin_physics, f"{folder}: twin_physics"))
        problem = UserError(
            f"{folder} was run on another twin ({ran}), not the one {'--twin ' + str(twin) if twin else 'of the default twin'} gives",
            "give the --twin file it was run with, or use another --out",
        )
    elif stored != settings:
        problem = UserError(f"{folder} was run with other settings ({stored.describe()})", "use another --out")
    if problem is not None:
        if spec.journal is not None:
            spec.journal.close()
        raise problem


def summarize(out: Path, morphs: list[str], seeds: list[int], gens: int) -> tuple[str, dict]:
    """Write study.md, study.csv and study.png from the runs' journals; return the Markdown table."""
    names = ["fitness"] + [g.name for g in genes(morphology("active"))]
    stats: dict[str, dict[str, tuple[float, float]]] = {}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    best: dict[str, float] = {}
    for m in morphs:
        journals = [Journal.open(run_folder(out, m, p, s)) for p in MUTATIONS for s in seeds]  # closed below
        last = gens - 1
        rows = [_generation_rows(j, last) for j in journals]
        fit = np.concatenate([r[0] for r in rows])
        genomes = np.vstack([r[1] for r in rows])
        morph_genes = [g.name for g in genes(morphology(m))]
        stats[m] = {"fitness": (float(fit.mean()), float(fit.std()))}
        stats[m].update({n: (float(genomes[:, i].mean()), float(genomes[:, i].std())) for i, n in enumerate(morph_genes)})
        best[m] = float(np.mean([_best_fitness(j) for j in journals]))
        per_gen = [np.concatenate([j.generation_fitness(g) for j in journals]) for g in range(gens)]
        curves[m] = (np.array([f.mean() for f in per_gen]), np.array([f.std() for f in per_gen]))
        for j in journals:
            j.close()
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


def _best_fitness(journal: Journal) -> float:
    best = journal.best()
    if best is None:
        raise UserError(f"{journal.folder} has no valid trial yet", "run the study again to finish it")
    return float(best["fitness"])


def _generation_rows(journal: Journal, generation: int) -> tuple[np.ndarray, np.ndarray]:
    trials = journal.valid_trials(generation)
    slots = sorted(trials)
    return np.array([trials[s][1].fitness for s in slots]), np.vstack([trials[s][0] for s in slots])


