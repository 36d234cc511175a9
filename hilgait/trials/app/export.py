"""A session's human-readable files: the journal's CSV/JSON exports and the Fig. 5-like plot.

``best.json`` holds the session's best by the one rule (``session_best``), its
genes by name, its walks and the play line; the luckiest trial is kept beside
it as ``best_single_trial``, labelled for what it is.
"""

from __future__ import annotations

import json
from pathlib import Path

from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.app.plots import fitness_plot
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import last_optimizer
from hilgait.trials.session.rewalk import session_best


def export_session(journal: Journal) -> dict[str, Path]:
    """evaluations.csv, generations.csv, best.json, settings.json and fitness.png in the session folder."""
    s = journal.settings
    names = tuple(g.name for g in genes(morphology(s.morphology)))
    out = journal.export(names)
    best = session_best(journal, last_optimizer(journal) if s.optimizer == "bo" else None)  # only bo's model decides the best
    if best is not None:
        single = json.loads(out["best.json"].read_text())
        doc = {**best.to_json(), "genes": dict(zip(names, best.genome)), "play": best.play_line(s.morphology), "best_single_trial": single}
        out["best.json"].write_text(json.dumps(doc, indent=2) + "\n")
    title = f"{s.morphology}, {s.optimizer}, pop {s.pop}, seed {s.seed}"
    out["fitness.png"] = fitness_plot(journal.generations(), journal.folder / "fitness.png", title)
    return out
