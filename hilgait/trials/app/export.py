"""A session's human-readable files: the journal's CSV/JSON exports and the Fig. 5-like plot."""

from __future__ import annotations

from pathlib import Path

from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.app.plots import fitness_plot
from hilgait.trials.session.journal import Journal


def export_session(journal: Journal) -> dict[str, Path]:
    """evaluations.csv, generations.csv, best.json, settings.json and fitness.png in the session folder."""
    s = journal.settings
    out = journal.export(tuple(g.name for g in genes(morphology(s.morphology))))
    title = f"{s.morphology}, {s.optimizer}, pop {s.pop}, seed {s.seed}"
    out["fitness.png"] = fitness_plot(journal.generations(), journal.folder / "fitness.png", title)
    return out
