"""The comparison's tables as row dicts, one key a CSV column: the same rows make the CSV files and the Markdown.

- ``table4.csv``: per group, the re-walked best gait's distance, time and
  speed, mean +/- std over its re-walks (one session) or over sessions (each
  by the mean of its re-walks), with the trials and the rig time spent;
- ``sessions.csv``: the same per session, and ``walks.csv``: every walk behind it;
- ``table3.csv``: per group, mean and std of the final population's fitness and
  genes (the paper's Table 3 reading, pooled over the group's sessions, ddof 0
  as ``hilgait study``) and of the sessions' re-walked bests;
- ``stats.csv``: bootstrap 95 % intervals of each group's best speed and of
  the differences between groups, and the Mann-Whitney U test of each pair;
- ``predictions.csv`` when trials carry the twin's ``extra["predicted_speed"]``:
  predicted against measured speed per trial.

A missing number (nan) is an empty CSV cell, and so is a missing value (None).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.app.compare.comparison import Comparison, Group
from hilgait.trials.app.compare.stats import bootstrap_ci, bootstrap_difference_ci, mean_std, rank_test

Row = dict[str, Any]

TABLE4 = (
    "group", "sessions", "over", "n", "walks", "source", "distance_mean_m", "distance_std_m", "time_mean_s", "time_std_s",
    "speed_mean_m_s", "speed_std_m_s", "trials_valid", "trials_invalid", "checks", "rig_time_s", "simulated_time_s", "unfinished",
)
SESSIONS = (
    "group", "session", "kind", "morphology", "optimizer", "seed", "generations_done", "generations", "best_source", "walks",
    "fitness_mean", "fitness_std", "distance_mean_m", "distance_std_m", "speed_mean_m_s", "speed_std_m_s",
    "trials_valid", "trials_invalid", "checks", "trial_time_s",
)
WALKS = ("group", "session", "source", "walk", "fitness", "distance_m", "time_s", "speed_m_s")
TABLE3 = ("group", "quantity", "population_mean", "population_std", "population_n", "best_mean", "best_std", "best_n")
STATS = (
    "what", "group_a", "group_b", "unit", "n_a", "n_b", "estimate_m_s", "ci_low_m_s", "ci_high_m_s", "mann_whitney_u", "p_two_sided", "verdict",
)
PREDICTIONS = ("group", "session", "predicted_speed_m_s", "measured_speed_m_s")
GROUP_STAT = "mean best speed"  # stats.csv's "what" of a group's row; a pair's is "difference of mean best speed"


@dataclass(frozen=True)
class Tables:
    """Every table of one comparison, computed once (the bootstrap is the slow part) for the CSV files and the Markdown."""

    table4: list[Row]
    sessions: list[Row]
    walks: list[Row]
    table3: list[Row]
    stats: list[Row]
    predictions: list[Row]

    def files(self) -> dict[str, tuple[tuple[str, ...], list[Row]]]:
        """CSV file name -> (columns, rows), in the order they are written and listed; predictions.csv only when there are any."""
        out = {
            "table4.csv": (TABLE4, self.table4), "sessions.csv": (SESSIONS, self.sessions), "walks.csv": (WALKS, self.walks),
            "table3.csv": (TABLE3, self.table3), "stats.csv": (STATS, self.stats),
        }
        if self.predictions:
            out["predictions.csv"] = (PREDICTIONS, self.predictions)
        return out


def tables(c: Comparison) -> Tables:
    return Tables(table4_rows(c), session_rows(c), walk_rows(c), table3_rows(c), stats_rows(c), prediction_rows(c))


def unfinished(g: Group) -> list[str]:
    """The group's sessions that stopped before their last generation, with how far they got."""
    return [f"{s.name} ({s.generations_done}/{s.settings.gens} generations)" for s in g.sessions if not s.finished]


def table4_rows(c: Comparison) -> list[Row]:
    """Per group: the re-walked best's distance, time and speed (over its walks, or over sessions), trials and time spent."""
    out = []
    for g in c.groups:
        several = len(g.sessions) > 1
        if several:
            dist, speed, tm, n = g.session_means("distance"), g.session_means("speed"), np.array([s.best.time for s in g.sessions]), len(g.sessions)
        else:
            b = g.sessions[0].best
            dist, speed, tm, n = b.distance, b.speed, np.full(len(b.speed), b.time), len(b.speed)
        (dm, ds), (tmm, ts), (vm, vs) = mean_std(dist), mean_std(tm), mean_std(speed)
        out.append(
            {
                "group": g.name,
                "sessions": len(g.sessions),
                "over": "sessions" if several else "walks",
                "n": n,
                "walks": sum(len(s.best.speed) for s in g.sessions),
                "source": ", ".join(sorted({s.best.source for s in g.sessions})),
                "distance_mean_m": dm, "distance_std_m": ds, "time_mean_s": tmm, "time_std_s": ts, "speed_mean_m_s": vm, "speed_std_m_s": vs,
                "trials_valid": sum(s.valid for s in g.sessions),
                "trials_invalid": sum(s.invalid for s in g.sessions),
                "checks": sum(s.checks for s in g.sessions),
                "rig_time_s": sum(s.trial_time_s for s in g.sessions if s.kind != "twin"),
                "simulated_time_s": sum(s.trial_time_s for s in g.sessions if s.kind == "twin"),
                "unfinished": "; ".join(unfinished(g)),
            }
        )
    return out


def session_rows(c: Comparison) -> list[Row]:
    """Per session: what walked it, how far it got, its best gait's walks (fitness, distance, speed), its trials and trial time."""
    out = []
    for g in c.groups:
        for s in g.sessions:
            b = s.best
            (fm, fs), (dm, ds), (vm, vs) = mean_std(b.fitness), mean_std(b.distance), mean_std(b.speed)
            out.append(
                {
                    "group": g.name, "session": str(s.folder), "kind": s.kind, "morphology": s.settings.morphology,
                    "optimizer": s.settings.optimizer, "seed": s.settings.seed, "generations_done": s.generations_done,
                    "generations": s.settings.gens, "best_source": b.source, "walks": len(b.speed),
                    "fitness_mean": fm, "fitness_std": fs, "distance_mean_m": dm, "distance_std_m": ds, "speed_mean_m_s": vm, "speed_std_m_s": vs,
                    "trials_valid": s.valid, "trials_invalid": s.invalid, "checks": s.checks, "trial_time_s": s.trial_time_s,
                }
            )
    return out


def walk_rows(c: Comparison) -> list[Row]:
    """Every walk of every session's best gait."""
    return [
        {"group": g.name, "session": str(s.folder), "source": s.best.source, "walk": i + 1, "fitness": f, "distance_m": d, "time_s": s.best.time,
         "speed_m_s": v}
        for g in c.groups
        for s in g.sessions
        for i, (f, d, v) in enumerate(zip(s.best.fitness, s.best.distance, s.best.speed))
    ]


def quantities() -> list[str]:
    """Table 3's quantities: fitness, then the genes in Table 1's order (the active robot's, which has them all)."""
    return ["fitness"] + [g.name for g in genes(morphology("active"))]


def table3_rows(c: Comparison) -> list[Row]:
    """Per group and quantity its sessions have: population mean, std, n; re-walked best mean, std, n (ddof 0)."""
    out = []
    for g in c.groups:
        for n in quantities():
            if n == "fitness":
                pop = np.concatenate([s.population_fitness for s in g.sessions])
                best = g.sample(c.unit, "fitness")
            else:
                have = [s for s in g.sessions if n in s.population_genes]
                if not have:
                    continue
                pop = np.concatenate([s.population_genes[n] for s in have])
                idx = {s.folder: [x.name for x in genes(morphology(s.settings.morphology))].index(n) for s in have}
                best = np.array([s.best.genome[idx[s.folder]] for s in have])
            (pm, ps), (bm, bs) = mean_std(pop, 0), mean_std(best, 0)
            out.append(
                {"group": g.name, "quantity": n, "population_mean": pm, "population_std": ps, "population_n": len(pop),
                 "best_mean": bm, "best_std": bs, "best_n": len(best)}
            )
    return out


def stats_rows(c: Comparison) -> list[Row]:
    """Per group: n, mean best speed and its bootstrap interval; per pair: the difference, its interval and the rank test."""
    out = []
    for g in c.groups:
        x = g.sample(c.unit)
        lo, hi = bootstrap_ci(x) or (None, None)
        out.append({**dict.fromkeys(STATS), "what": GROUP_STAT, "group_a": g.name, "unit": c.unit, "n_a": len(x), "estimate_m_s": float(np.mean(x)),
                    "ci_low_m_s": lo, "ci_high_m_s": hi})
    for a, b in combinations(c.groups, 2):
        x, y = a.sample(c.unit), b.sample(c.unit)
        lo, hi = bootstrap_difference_ci(x, y) or (None, None)
        t = rank_test(x, y)
        out.append(
            {"what": "difference of mean best speed", "group_a": a.name, "group_b": b.name, "unit": c.unit, "n_a": t.n1, "n_b": t.n2,
             "estimate_m_s": float(np.mean(x) - np.mean(y)), "ci_low_m_s": lo, "ci_high_m_s": hi, "mann_whitney_u": t.u, "p_two_sided": t.p,
             "verdict": t.describe(c.unit)}
        )
    return out


def prediction_rows(c: Comparison) -> list[Row]:
    """Every valid trial that carries the twin's prediction: predicted against measured speed."""
    return [
        {"group": g.name, "session": str(s.folder), "predicted_speed_m_s": a, "measured_speed_m_s": b}
        for g in c.groups
        for s in g.sessions
        for a, b in s.predictions
    ]


def _cell(x: Any) -> Any:
    """A CSV cell: an empty cell for a missing number (None is written empty by csv itself)."""
    return "" if isinstance(x, float) and math.isnan(x) else x


def write_csvs(t: Tables, out: Path) -> dict[str, Path]:
    """Each table into ``out/<name>.csv`` (csv.DictWriter, the columns in the order above); the files written, by name."""
    files = {}
    for name, (columns, rows) in t.files().items():
        files[name] = out / name
        with open(files[name], "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns)
            w.writeheader()
            w.writerows({k: _cell(v) for k, v in r.items()} for r in rows)
    return files
