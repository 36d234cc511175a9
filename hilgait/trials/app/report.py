"""A session's report: fitness per generation, speed per trial, servo temperatures, the best gait.

``hilgait report DIR`` (and the end of every session) writes ``report.png``
(four panels) plus the exports (CSV, best.json) into the session folder and
returns the text summary it prints.

Where the trials carry the twin's prediction (``extra["predicted_speed"]``, a
rig session's predictor), two more panels show measured against predicted
speed per trial and the running Spearman rank correlation of the two (how far
the twin's ranking of gaits can be trusted for this robot), ``predictions.csv``
lists them per trial, and the summary states the correlation as it grew.
A session over several rigs adds the rig effect (``compare/rigs.py``): each
rig's reference-gait speed and its offset on the shared candidates, with
bootstrap intervals.
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.app.compare.rigs import rig_effects, rig_lines
from hilgait.trials.app.export import export_session
from hilgait.trials.app.summary import best_lines, plural, prior_line, walk_counts
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import last_optimizer, prior_stats
from hilgait.trials.session.rewalk import rewalk_summary, session_best


def session_kind(journal: Journal) -> str:
    """What walked the session's trials: the twin, the virtual rig of a dry run, or the robot."""
    if journal.meta("dry_run") is not None:
        return "dry run (virtual rig)"
    return "on the robot" if journal.settings.robot == "dynamixel" else "on the twin"


def write_report(journal: Journal) -> tuple[Path | None, str]:
    """Draw report.png and return (its path, a short text summary); an empty session gets one line and no plot."""
    settings = journal.settings
    rows = journal.trial_rows()
    if not rows:
        return None, f"{journal.folder}: no trial yet ({settings.describe()}, {session_kind(journal)}): nothing to report"
    export_session(journal)
    checks = journal.checks()
    predictions = predicted_rows(rows)
    path = _draw(journal, rows, checks, predictions)
    lines = _summary(journal, rows, checks)
    if predictions:
        lines.extend(prediction_lines(predictions, write_predictions(journal.folder / "predictions.csv", predictions)))
    lines.append(f"report: {path}")
    return path, "\n".join(lines)


def _draw(journal: Journal, rows: list[dict[str, Any]], checks: list[dict[str, Any]], predictions: list[dict[str, Any]]) -> Path:
    """report.png: fitness per generation, speed per trial, the hottest servo, the best gait's genes (and the twin's predictions)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    settings = journal.settings
    fig = Figure(figsize=(12, 12 if predictions else 8), dpi=90)
    FigureCanvasAgg(fig)
    if predictions:
        (a, b), (c, d), (e, f) = fig.subplots(3, 2)
        prediction_panels(e, f, predictions)
    else:
        (a, b), (c, d) = fig.subplots(2, 2)
    fig.suptitle(f"{journal.folder.name}: {settings.morphology}, {settings.optimizer}, pop {settings.pop}, {session_kind(journal)}")
    _fitness_panel(a, journal.generations())
    _speed_panel(b, rows, checks)
    _temperature_panel(c, rows, settings.robot)
    best = journal.best()
    if best is not None:
        names = [x.name for x in genes(morphology(settings.morphology))]
        d.barh(range(len(names)), best["genome"])
        d.set_yticks(range(len(names)), names, fontsize=8)
        d.set_xlim(0, 1)
    d.set(title="best gait's genes", xlabel="gene value (0 = Table 1's low, 1 = high)")
    fig.tight_layout()
    path = journal.folder / "report.png"
    fig.savefig(path)
    return path


def _fitness_panel(ax: Any, gens: list[dict[str, Any]]) -> None:
    from matplotlib.ticker import MaxNLocator

    if gens:
        g = np.array([r["generation"] for r in gens]) + 1
        mean, std = np.array([r["mean"] for r in gens]), np.array([r["std"] for r in gens])
        ax.fill_between(g, mean - std, mean + std, alpha=0.3)
        ax.plot(g, mean, "o-", label="mean +/- std")
        ax.plot(g, [r["best"] for r in gens], "--", label="best")
        ax.legend()
    ax.set(title="fitness per generation", xlabel="generation", ylabel="fitness (Eq. 2)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _speed_panel(ax: Any, rows: list[dict[str, Any]], checks: list[dict[str, Any]]) -> None:
    ok = [r for r in rows if r["valid"] and not r["failed"]]
    bad = [r for r in rows if not r["valid"]]
    ax.plot([r["id"] for r in ok], [r["speed"] for r in ok], ".", label="population")
    for kind, marker in (("reference", "s"), ("elite", "^"), ("rewalk", "*")):
        ks = [k for k in checks if k["kind"] == kind and k["valid"]]
        if ks:
            ax.plot([k["after_trial"] for k in ks], [k["speed"] for k in ks], marker, label=f"{kind} gait")
    if bad:
        ax.plot([r["id"] for r in bad], [0.0] * len(bad), "x", color="red", label="invalid (re-run)")
    bad_checks = [k for k in checks if not k["valid"]]
    if bad_checks:
        ax.plot([k["after_trial"] for k in bad_checks], [0.0] * len(bad_checks), "+", color="darkred", label="invalid check or re-walk")
    ax.set(title="speed per trial", xlabel="trial", ylabel="speed (m/s)")
    ax.legend()


def _temperature_panel(ax: Any, rows: list[dict[str, Any]], robot: str) -> None:
    temps = [(r["id"], r["extra"].get("peak_temperature_c", math.nan)) for r in rows]
    temps = [(i, t) for i, t in temps if t is not None and math.isfinite(t)]
    if temps:
        ax.plot(*zip(*temps), ".-")
        ax.axhline(70.0, color="red", lw=0.8, label="stop (70 C)")
        ax.legend()
    else:
        none = "no servo temperatures (the twin has none)" if robot == "twin" else "no temperatures journaled"
        ax.text(0.5, 0.5, none, ha="center", va="center", transform=ax.transAxes)
    ax.set(title="hottest servo per trial", xlabel="trial", ylabel="peak temperature (C)")


def _summary(journal: Journal, rows: list[dict[str, Any]], checks: list[dict[str, Any]]) -> list[str]:
    """The report's text: walk counts, the invalid-walk rate and reasons, failed genomes, the session's best and its
    evidence, the bo prior, the re-walked candidates and the reference gait's drift."""
    settings = journal.settings
    best = journal.best()
    lines = [f"{journal.folder}: {len(journal.generations())}/{settings.gens} generations, {session_kind(journal)}, {walk_counts(rows, checks)}"]
    lines += _invalid_lines([*rows, *checks])
    for r in (r for r in rows if r["failed"]):
        attempts = r["extra"].get("failed_attempts", "?")
        lines.append(
            f"failed genome: generation {r['generation'] + 1} slot {r['slot'] + 1}, {attempts} failed attempts, scored as standing ({r['fitness']:.2f})"
        )
    opt = last_optimizer(journal) if settings.optimizer == "bo" else None  # only bo's model decides the best and has a prior
    chosen = session_best(journal, opt)
    if chosen is not None:
        lines.extend(best_lines(chosen, morphology(settings.morphology)))
    explained = prior_line(prior_stats(opt))
    if explained is not None:
        lines.append(explained)
    if best is not None and (chosen is None or tuple(best["genome"]) != chosen.genome or chosen.rule != "best single trial"):
        lines.append(
            f"best single trial (the luckiest walk): fitness {best['fitness']:.2f}, {best['distance']:.3f} m at {best['speed']:.3f} m/s"
            f" (generation {best['generation'] + 1})"
        )
    for k, c in enumerate(rewalk_summary(journal), start=1):
        spread = f" +/- {c['speed_std']:.3f}" if c["walks"] > 1 else ""
        lines.append(f"re-walked candidate {k}: {c['speed_mean']:.3f}{spread} m/s, fitness {c['fitness_mean']:.2f} ({plural(c['walks'], 'walk')})")
    refs = [k for k in checks if k["kind"] == "reference" and k["valid"]]
    if len(refs) >= 2:
        first, last = refs[0]["speed"], refs[-1]["speed"]
        lines.append(f"reference gait: {first:.3f} m/s first, {last:.3f} m/s last ({len(refs)} walks): drift {last - first:+.3f} m/s")
    lines += rig_lines(rig_effects(journal))  # a fleet's: how differently its rigs walk
    return lines


def _invalid_lines(every: list[dict[str, Any]]) -> list[str]:
    """The invalid-walk rate over every walk (trials and checks), not counting the walks that say nothing about the
    gait, and the reasons counted."""
    host = sum(1 for r in every if not r["valid"] and r["invalid"] is not None and not r["invalid"].counts_as_attempt)
    reasons: dict[str, int] = {}
    for r in every:
        if not r["valid"]:
            key = r["invalid"].value if r["invalid"] is not None else "?"
            reasons[key] = reasons.get(key, 0) + 1
    rate = 100.0 * (sum(reasons.values()) - host) / len(every)
    lines = [
        f"invalid-walk rate {rate:.1f} % of {len(every)} walks, trials and checks (not counting {host} that say nothing about the gait:"
        " the operator, the host, the bus, tracking or the battery)"
    ]
    if reasons:
        lines.append("invalid walks: " + ", ".join(f"{n} {k}" for k, n in sorted(reasons.items())))
    return lines


def predicted_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The valid (walked) trials that carry the twin's predicted speed, in trial order."""
    return [r for r in rows if r["valid"] and not r["failed"] and r["extra"].get("predicted_speed") is not None and r["speed"] is not None]


def running_spearman(measured: np.ndarray, predicted: np.ndarray, at_least: int = 5) -> np.ndarray:
    """Spearman's rho of the first k trials' measured and predicted speeds, for each k (NaN below ``at_least`` trials or without spread)."""
    out = np.full(len(measured), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a constant input: rho undefined, NaN
        for k in range(at_least, len(measured) + 1):
            m, p = measured[:k], predicted[:k]
            if np.ptp(m) > 0 and np.ptp(p) > 0:
                out[k - 1] = float(spearmanr(m, p).statistic)
    return out


def prediction_panels(e: Any, f: Any, predictions: list[dict[str, Any]]) -> None:
    ids = np.array([r["id"] for r in predictions])
    measured = np.array([r["speed"] for r in predictions], dtype=float)
    predicted = np.array([r["extra"]["predicted_speed"] for r in predictions], dtype=float)
    e.plot(ids, measured, ".", label="measured (rig)")
    e.plot(ids, predicted, "x", label="predicted (twin)")
    e.set(title="speed per trial: measured and the twin's prediction", xlabel="trial", ylabel="speed (m/s)")
    e.legend()
    rho = running_spearman(measured, predicted)
    f.plot(ids, rho, "-")
    f.axhline(0.0, color="grey", lw=0.8)
    f.set_ylim(-1.05, 1.05)
    f.set(title="Spearman rank correlation, measured vs predicted (running)", xlabel="trial", ylabel="Spearman rho")


def write_predictions(path: Path, predictions: list[dict[str, Any]]) -> Path:
    """predictions.csv: per trial, measured and predicted speed (m/s) and the running Spearman rho."""
    measured = np.array([r["speed"] for r in predictions], dtype=float)
    predicted = np.array([r["extra"]["predicted_speed"] for r in predictions], dtype=float)
    rho = running_spearman(measured, predicted)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "generation", "slot", "measured_speed", "predicted_speed", "measured_minus_predicted", "running_spearman"])
        for r, m, p, s in zip(predictions, measured, predicted, rho):
            w.writerow([r["id"], r["generation"], r["slot"], f"{m:.4f}", f"{p:.4f}", f"{m - p:+.4f}", "" if math.isnan(s) else f"{s:.3f}"])
    return path


def prediction_lines(predictions: list[dict[str, Any]], csv_path: Path) -> list[str]:
    """The summary's lines on the reality gap: error, rank correlation (final and as it grew), the last trials."""
    measured = np.array([r["speed"] for r in predictions], dtype=float)
    predicted = np.array([r["extra"]["predicted_speed"] for r in predictions], dtype=float)
    rho = running_spearman(measured, predicted)
    n = len(predictions)
    final = "n/a (fewer than 5 trials)" if math.isnan(rho[-1]) else f"{rho[-1]:.2f}"
    lines = [
        f"twin predictions: {n} trial{'s' if n != 1 else ''}, median |measured - predicted| {np.median(np.abs(measured - predicted)):.3f} m/s, "
        f"measured - predicted {np.mean(measured - predicted):+.3f} m/s on average; Spearman rho {final}"
    ]
    marks = sorted({k for k in (5, 10, 20, 50, 100, 200, 500, 1000) if k < n} | {n})
    grew = [f"{k}: {rho[k - 1]:.2f}" for k in marks if not math.isnan(rho[k - 1])]
    if len(grew) > 1:
        lines.append("  running Spearman rho after trials " + ", ".join(grew))
    lines.append("  trial  measured  predicted (m/s), the last ones:")
    for r, m, p in list(zip(predictions, measured, predicted))[-5:]:
        lines.append(f"  {r['id']:>5}  {m:8.3f}  {p:9.3f}")
    lines.append(f"  every trial: {csv_path}")
    return lines


def report(folder: Path) -> int:
    """``hilgait report DIR``: draw the report and print its summary."""
    with Journal.open(folder) as journal:
        _, text = write_report(journal)
    print(text)
    return 0
