"""One session as the comparison reads it from its journal: the walks of its best gait, its final population, its trial time.

- **The walks of a session's best gait.** The re-walk phase's checks (kind
  ``rewalk``; of its re-walked candidates, the one with the best mean fitness);
  without them, every valid walk of the journal's best genome after its first
  (the one that made it the best, so the luckiest): elite checks, and the
  GA's own elite slot, which walks the elite again every generation; without
  any, the best trial alone, said in a note (it is biased upward).
- **Trial time.** Twin sessions: simulated time, (warm-up + scored periods) x
  gait period per trial and check. Rig and dry-run sessions: a trial's own
  ``extra["duration_s"]`` where a runner journals one, else the wall-clock gap
  to the journal's previous trial or check (so rests count); a gap over
  ``INTERRUPTION_S`` is an interruption and counts as the planned trial length.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.session.journal import JOURNAL, Journal
from hilgait.trials.session.loop import last_optimizer
from hilgait.trials.session.rewalk import session_best
from hilgait.trials.session.settings import SessionSettings

POPULATION_OPTIMIZERS = ("ga", "cmaes", "random", "optuna-cmaes")  # a generation is a population (optuna-cmaes: popsize = pop); others: the last pop trials
INTERRUPTION_S = 1800.0  # a gap between two journaled trials longer than this is an interruption, not rig time
DURATION_KEY = "duration_s"  # a trial's own length, where the runner journals it in extra


@dataclass(frozen=True)
class Walks:
    """The walks of one session's best gait: what Table 4 reads."""

    source: str  # "re-walk phase", "elite re-walks", "best trial"
    genome: tuple[float, ...]
    fitness: np.ndarray
    distance: np.ndarray  # m
    speed: np.ndarray  # m/s
    time: float  # s, the scored part of one walk (periods x gait period)
    note: str = ""
    predicted_speed: float | None = None  # m/s, the twin's prediction for this gait, where journaled


@dataclass(frozen=True)
class Session:
    """What the comparison needs from one journal (read once; the journal is closed afterwards)."""

    folder: Path
    settings: SessionSettings
    kind: str  # "twin", "dry run" or "rig"
    generations_done: int
    valid: int
    invalid: int
    checks: int
    trial_time_s: float  # simulated (twin) or rig time
    best: Walks
    population_label: str
    population_fitness: np.ndarray
    population_genes: dict[str, np.ndarray]
    curve_trials: np.ndarray  # attempt number of each trial (1-based)
    curve_time_s: np.ndarray  # trial time spent by the end of each trial
    curve_speed: np.ndarray  # best valid speed so far (nan before the first valid trial)
    predictions: np.ndarray  # (n, 2): predicted, measured speed of the trials that carry a prediction

    @property
    def deterministic(self) -> bool:
        return self.kind == "twin"

    @property
    def finished(self) -> bool:
        return self.generations_done >= self.settings.gens

    @property
    def name(self) -> str:
        return short_name(self.folder)

    def key(self, by: str) -> str:
        if by == "twin":
            return self.kind
        if by == "seed":
            return f"seed {self.settings.seed}"
        return str(getattr(self.settings, by))


def short_name(folder: Path) -> str:
    """A session's name in tables: the last two parts of its folder."""
    parts = Path(folder).parts
    return "/".join(parts[-2:]) if len(parts) >= 2 else str(folder)


def expand(paths: Sequence[Path]) -> list[Path]:
    """Session folders: each path itself if it holds a journal, else the sessions of a study folder in it (one or two levels down)."""
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if (p / JOURNAL).is_file():
            found = [p]
        else:
            found = sorted({j.parent for j in (*p.glob(f"*/{JOURNAL}"), *p.glob(f"*/*/{JOURNAL}"))}) if p.is_dir() else []
        if not found:
            raise UserError(
                f"{p} is not a session: no {JOURNAL} in it or in a study's <morphology>/<run>/ folders",
                "give session folders (logs/...) or a study folder (hilgait study --out DIR)",
            )
        out.extend(f for f in found if f.resolve() not in {o.resolve() for o in out})
    return out


def read_session(folder: Path) -> Session:
    """Read one session's walks, population, trial time and predictions from its journal."""
    with Journal.open(folder) as j:
        s = j.settings
        kind = "dry run" if j.meta("dry_run") is not None else ("twin" if s.robot == "twin" and j.meta("config") is None else "rig")
        rows = j.trial_rows()
        results = j.trial_results()
        assert len(rows) == len(results), "trial_rows and trial_results disagree"
        for row, (_, _, genome, _) in zip(rows, results):
            row["genome"] = tuple(genome)
        checks = j.checks()
        gens = j.generations()
        best_trial = j.best()
        valid, invalid = j.count_trials()
        if best_trial is None:
            raise UserError(f"{folder} has no valid trial: its group would be empty", "drop it, or resume it first (hilgait evolve --resume)")
        chosen = session_best(j, last_optimizer(j) if s.optimizer == "bo" else None)  # the one rule: the gait compared is best.json's
        walks = _best_walks(s, rows, checks, best_trial, None if chosen is None else chosen.genome)
        label, pop_fit, pop_genes = _population(j, s, rows, gens)
    durations = _durations(s, kind, rows, checks)
    ends = np.cumsum([d for _, d, _ in durations])
    end_of = {rid: float(t) for (rid, _, is_trial), t in zip(durations, ends) if is_trial}
    trial_end = np.array([end_of[r["id"]] for r in rows], dtype=float)
    speeds = np.array([r["speed"] if r["valid"] else math.nan for r in rows], dtype=float)
    best_so_far = np.fmax.accumulate(speeds) if len(speeds) else speeds
    pred = np.array([(r["extra"]["predicted_speed"], r["speed"]) for r in rows if r["valid"] and r["extra"].get("predicted_speed") is not None], dtype=float)
    return Session(
        folder=folder,
        settings=s,
        kind=kind,
        generations_done=len(gens),
        valid=valid,
        invalid=invalid,
        checks=len(checks),
        trial_time_s=float(ends[-1]) if len(ends) else 0.0,
        best=walks,
        population_label=label,
        population_fitness=pop_fit,
        population_genes=pop_genes,
        curve_trials=np.arange(1, len(rows) + 1),
        curve_time_s=trial_end,
        curve_speed=best_so_far,
        predictions=pred.reshape(-1, 2),
    )


def _best_walks(
    s: SessionSettings, rows: list[dict[str, Any]], checks: list[dict[str, Any]], best_trial: dict[str, Any], chosen: tuple[float, ...] | None = None,
) -> Walks:
    """The walks of the session's best (``chosen``, by ``session_best``'s rule): its re-walks, else its later walks, else its one trial."""
    walk_time = s.periods * s.gait_period
    rewalks = [c for c in checks if c["kind"] == "rewalk" and c["valid"]]
    by_genome: dict[tuple[float, ...], list[dict[str, Any]]] = {}
    for c in rewalks:
        by_genome.setdefault(tuple(c["genome"]), []).append(c)
    if by_genome and (chosen is None or chosen in by_genome):
        genome = chosen if chosen is not None else max(by_genome, key=lambda g: float(np.mean([c["fitness"] for c in by_genome[g]])))
        note = f"the session's best of {len(by_genome)} re-walked candidates" if len(by_genome) > 1 else ""
        return _walks("re-walk phase", genome, by_genome[genome], walk_time, note, _prediction(rows, checks, genome))
    genome = chosen if chosen is not None else tuple(best_trial["genome"])
    same = [r for r in rows if r["valid"] and not r.get("failed") and r["genome"] == genome]
    same += [c for c in checks if c["kind"] == "elite" and c["valid"] and tuple(c["genome"]) == genome]
    same.sort(key=lambda w: w["wall_time"])
    if len(same) > 1:
        return _walks(
            "elite re-walks",
            genome,
            same[1:],
            walk_time,
            "no re-walk phase: the best genome's later walks (elite checks, the GA's elite slot)",
            _prediction(rows, checks, genome),
        )
    return _walks(
        "best trial",
        genome,
        same[:1] or [best_trial],
        walk_time,
        "not re-walked: the best trial alone (the luckiest walk, biased upward)",
        _prediction(rows, checks, genome),
    )


def _walks(source: str, genome: tuple[float, ...], walked: list[dict[str, Any]], walk_time: float, note: str, predicted: float | None) -> Walks:
    def col(k: str) -> np.ndarray:
        return np.array([w[k] for w in walked], dtype=float)

    return Walks(source, genome, col("fitness"), col("distance"), col("speed"), walk_time, note, predicted)


def _prediction(rows: list[dict[str, Any]], checks: list[dict[str, Any]], genome: tuple[float, ...]) -> float | None:
    for w in (*rows, *checks):
        if tuple(w["genome"]) == genome and w["extra"].get("predicted_speed") is not None:
            return float(w["extra"]["predicted_speed"])
    return None


def _population(j: Journal, s: SessionSettings, rows: list[dict[str, Any]], gens: list[dict[str, float]]) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:
    """The final population: the last finished generation (or the one in progress), or the last pop valid trials."""
    names = [g.name for g in genes(morphology(s.morphology))]
    if s.optimizer in POPULATION_OPTIMIZERS:
        if gens:
            g, label = int(gens[-1]["generation"]), f"generation {int(gens[-1]['generation']) + 1}"
        else:
            g = max(r["generation"] for r in rows if r["valid"])
            label = f"generation {g + 1} (unfinished)"
        trials = j.valid_trials(g)
        slots = sorted(trials)
        fit = np.array([trials[k][1].fitness for k in slots], dtype=float)
        genomes = np.vstack([trials[k][0] for k in slots])
    else:
        last = [r for r in rows if r["valid"]][-s.pop :]
        label = f"last {len(last)} trials"
        fit = np.array([r["fitness"] for r in last], dtype=float)
        genomes = np.array([r["genome"] for r in last], dtype=float)
    return label, fit, {n: genomes[:, i] for i, n in enumerate(names)}


def _durations(s: SessionSettings, kind: str, rows: list[dict[str, Any]], checks: list[dict[str, Any]]) -> list[tuple[int, float, bool]]:
    """(id, seconds, is a population trial) for every trial and check, in the order they were walked."""
    planned = (s.warmup_periods + s.periods) * s.gait_period
    events = sorted(
        [(r["wall_time"], r["id"], True, r["extra"]) for r in rows] + [(c["wall_time"], c["id"], False, c["extra"]) for c in checks], key=lambda e: e[0]
    )
    if kind == "twin":
        return [(i, planned, t) for _, i, t, _ in events]
    out, last = [], None
    for wall, i, is_trial, extra in events:
        if extra.get(DURATION_KEY) is not None:
            d = float(extra[DURATION_KEY])
        elif last is None or wall - last > INTERRUPTION_S:
            d = s.move_s + planned
        else:
            d = wall - last
        out.append((i, d, is_trial))
        last = wall
    return out
