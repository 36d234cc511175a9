"""Sessions side by side: which morphology walks fastest on this robot, and how sure we are (the paper's Tables 3 and 4).

``hilgait compare SESSION...`` reads rig, dry-run and twin sessions (a study
folder stands for the sessions in it), groups them (by morphology, or by
optimizer, seed or what walked the trials) and writes, into ``--out``:

- ``compare.md``: everything below, as Markdown tables a paper can cite;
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
  predicted against measured speed per group (the reality gap);
- ``best_so_far.png`` (best speed so far against trials and trial time) and
  ``rewalk_spread.png`` (every walk of every group's best gaits).

Choices (the paper is silent; docs/operator.md says the same):

- **The walks of a session's best gait.** The re-walk phase's checks (kind
  ``rewalk``; of its re-walked candidates, the one with the best mean fitness);
  without them, every valid walk of the journal's best genome after its first
  (the one that made it the best, so the luckiest): elite checks, and the
  GA's own elite slot, which walks the elite again every generation; without
  any, the best trial alone, said in a note (it is biased upward).
- **The unit compared.** Walks of one session's best when every group is one
  session on a noisy robot (rig or dry run); otherwise sessions, each by the
  mean of its best gait's walks. A twin session is deterministic (a re-walk
  repeats the number), so the twin's unit is always the session.
- **Statistics.** The bootstrap is scipy's percentile bootstrap of the mean
  (``N_RESAMPLES`` resamples, seeded with ``BOOTSTRAP_SEED``: the same files
  give the same intervals); below 2 values there is no interval. The rank
  test is ``scipy.stats.mannwhitneyu`` (two-sided; exact without ties at small
  n). With n1 and n2 values it cannot give a p below 2 / C(n1 + n2, n1); when
  that is above 0.05 the table says "not enough walks" and how many are needed.
- **Trial time.** Twin sessions: simulated time, (warm-up + scored periods) x
  gait period per trial and check. Rig and dry-run sessions: a trial's own
  ``extra["duration_s"]`` where a runner journals one, else the wall-clock gap
  to the journal's previous trial or check (so rests count); a gap over
  ``INTERRUPTION_S`` is an interruption and counts as the planned trial length.
- **Power.** ``rewalks_for_difference``: re-walks per group to detect a speed
  difference delta at the trial noise sigma the sessions measured (the pooled
  within-session std of re-walks of one gait), normal approximation.

Nothing is written when a comparison is refused (``UserError``): a folder that
is not a session, a group without a valid trial, or trial settings that differ
between the sessions without ``allow_mixed``.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from hilgait.errors import UserError
from hilgait.gait.genome import genes
from hilgait.morphology import morphology
from hilgait.trials.session.journal import JOURNAL, Journal
from hilgait.trials.session.settings import SessionSettings

GROUP_KEYS = ("morphology", "optimizer", "seed", "twin")
MORPHOLOGY_ORDER = ("active", "static", "nofoot")  # the paper's column order
TRIAL_SETTINGS = ("periods", "warmup_periods", "tick_hz", "gait_period", "duty")
POPULATION_OPTIMIZERS = ("ga", "cmaes", "random", "optuna-cmaes")  # a generation is a population (optuna-cmaes: popsize = pop); others: the last pop trials
BOOTSTRAP_SEED = 14
N_RESAMPLES = 9999
ALPHA = 0.05
POWER = 0.8
DELTA_SPEED = 0.02  # m/s: the difference the operator's guide asks to detect
INTERRUPTION_S = 1800.0  # a gap between two journaled trials longer than this is an interruption, not rig time
DURATION_KEY = "duration_s"  # a trial's own length, where the runner journals it in extra
Values = Sequence[float] | np.ndarray  # a 1-D sample
PAPER_TABLE4 = {"active": (3.46, 40.86, 0.08), "static": (6.91, 28.04, 0.24), "nofoot": (3.46, 117.63, 0.03)}  # m, s, m/s


# -- the statistics: pure functions on 1-D arrays -------------------------------------------------


def bootstrap_ci(sample: Values, seed: int = BOOTSTRAP_SEED, n_resamples: int = N_RESAMPLES, level: float = 0.95) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``sample``; None below 2 values.

    Resample i: x[rng.integers(0, n, n)] with rng = default_rng(seed); the
    interval is the (1 - level)/2 and (1 + level)/2 percentiles of the resampled means.
    """
    x = np.asarray(sample, dtype=float)
    if len(x) < 2:
        return None
    r = stats.bootstrap((x,), np.mean, n_resamples=n_resamples, method="percentile", confidence_level=level, rng=np.random.default_rng(seed), vectorized=True)
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def bootstrap_difference_ci(
    a: Values, b: Values, seed: int = BOOTSTRAP_SEED, n_resamples: int = N_RESAMPLES, level: float = 0.95
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of mean(a) - mean(b), a and b resampled independently; None if either has < 2 values."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(x) < 2 or len(y) < 2:
        return None

    def diff(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(u, axis=axis) - np.mean(v, axis=axis)

    r = stats.bootstrap((x, y), diff, n_resamples=n_resamples, method="percentile", confidence_level=level, rng=np.random.default_rng(seed), vectorized=True)
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def smallest_p(n1: int, n2: int) -> float:
    """The smallest two-sided p-value a rank test of n1 against n2 values can give: 2 / C(n1 + n2, n1) (no ties)."""
    if n1 < 1 or n2 < 1:
        return 1.0
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))


def walks_needed(alpha: float = ALPHA, n_other: int | None = None) -> int | None:
    """The fewest values per group (or, given ``n_other`` in the other group, in this one) that let the rank test reach ``alpha``."""
    if n_other is not None and n_other < 1:
        return None
    for n in range(1, 10_000):
        if smallest_p(n, n if n_other is None else n_other) <= alpha:
            return n
    return None


@dataclass(frozen=True)
class RankTest:
    """Mann-Whitney U of a against b (two-sided): U of a, its p-value, or ``p`` None with how many values would be needed."""

    n1: int
    n2: int
    u: float
    p: float | None  # None: not enough values for the test to reach ALPHA
    needed: int | None  # values per group that would be enough (equal groups)
    needed_smaller: int | None  # or values in the smaller group, with the larger as it is

    @property
    def enough(self) -> bool:
        return self.p is not None

    def describe(self, unit: str = "walks") -> str:
        if self.enough:
            return f"U = {self.u:g}, p = {self.p:.3g} ({self.n1} vs {self.n2} {unit})"
        more = f", or {self.needed_smaller} in the smaller group" if self.needed_smaller and self.n1 != self.n2 else ""
        return (
            f"not enough {unit} ({self.n1} vs {self.n2}: the smallest attainable p is {smallest_p(self.n1, self.n2):.3g} > {ALPHA}; "
            f"needs {self.needed} per group{more})"
        )


def rank_test(a: Values, b: Values, alpha: float = ALPHA) -> RankTest:
    """Mann-Whitney U (scipy, two-sided) of a against b, refusing a p-value when 2 / C(n1 + n2, n1) > alpha."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n1, n2 = len(x), len(y)
    u = float(stats.mannwhitneyu(x, y, alternative="two-sided").statistic) if n1 and n2 else math.nan
    needed, smaller = walks_needed(alpha), walks_needed(alpha, max(n1, n2))
    if smallest_p(n1, n2) > alpha:
        return RankTest(n1, n2, u, None, needed, smaller)
    p = float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)
    return RankTest(n1, n2, u, p, needed, smaller)


def rewalks_for_difference(sigma: float, delta: float = DELTA_SPEED, alpha: float = ALPHA, power: float = POWER) -> int:
    """Walks per group to detect a mean difference ``delta`` at noise ``sigma`` (two-sided, normal approximation).

    n = 2 (z_{1-alpha/2} + z_{power})^2 sigma^2 / delta^2, rounded up (at least 1).
    """
    z = stats.norm.ppf(1.0 - alpha / 2.0) + stats.norm.ppf(power)
    return max(1, math.ceil(2.0 * z * z * sigma * sigma / (delta * delta)))


def pooled_std(samples: Sequence[Values]) -> tuple[float, int] | None:
    """Pooled within-sample std, sqrt(sum (n_i - 1) s_i^2 / sum (n_i - 1)), and its degrees of freedom; None without a sample of 2."""
    parts = [np.asarray(s, dtype=float) for s in samples if len(s) >= 2]
    dof = sum(len(s) - 1 for s in parts)
    if not dof:
        return None
    return float(math.sqrt(sum(((s - s.mean()) ** 2).sum() for s in parts) / dof)), dof


# -- one session, read through its journal -------------------------------------------------------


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
        return _short(self.folder)

    def key(self, by: str) -> str:
        if by == "twin":
            return self.kind
        if by == "seed":
            return f"seed {self.settings.seed}"
        return str(getattr(self.settings, by))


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
        walks = _best_walks(s, rows, checks, best_trial)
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


def _best_walks(s: SessionSettings, rows: list[dict[str, Any]], checks: list[dict[str, Any]], best_trial: dict[str, Any]) -> Walks:
    walk_time = s.periods * s.gait_period
    rewalks = [c for c in checks if c["kind"] == "rewalk" and c["valid"]]
    if rewalks:
        by_genome: dict[tuple[float, ...], list[dict[str, Any]]] = {}
        for c in rewalks:
            by_genome.setdefault(tuple(c["genome"]), []).append(c)
        genome, walked = max(by_genome.items(), key=lambda kv: float(np.mean([c["fitness"] for c in kv[1]])))
        note = f"the best (by mean fitness) of {len(by_genome)} re-walked candidates" if len(by_genome) > 1 else ""
        return _walks("re-walk phase", genome, walked, walk_time, note, _prediction(rows, checks, genome))
    genome = tuple(best_trial["genome"])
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
        [best_trial],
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


# -- the comparison -------------------------------------------------------------------------------


@dataclass
class Group:
    name: str
    sessions: list[Session]

    @property
    def deterministic(self) -> bool:
        return any(s.deterministic for s in self.sessions)

    def session_means(self, what: str) -> np.ndarray:
        return np.array([float(np.mean(getattr(s.best, what))) for s in self.sessions])

    def sample(self, unit: str, what: str = "speed") -> np.ndarray:
        """The values compared: the one session's walks, or one mean per session."""
        if unit == "walks":
            return np.asarray(getattr(self.sessions[0].best, what), dtype=float)
        return self.session_means(what)


@dataclass
class Comparison:
    by: str
    groups: list[Group]
    unit: str  # "walks" or "sessions"
    mixed: list[str] = field(default_factory=list)  # trial settings that differ (allowed with allow_mixed)

    @property
    def unit_text(self) -> str:
        if self.unit == "walks":
            return "walks of each group's one session's best gait"
        return "sessions, each by the mean speed of its best gait's walks (a twin session is deterministic: it counts once)"


def compare(paths: Sequence[Path], by: str = "morphology", allow_mixed: bool = False) -> Comparison:
    """Read and group the sessions, refusing what cannot be compared (nothing is written)."""
    if by not in GROUP_KEYS:
        raise UserError(f"--by {by!r}: not one of {', '.join(GROUP_KEYS)}")
    sessions = [read_session(f) for f in expand(paths)]
    grouped: dict[str, list[Session]] = {}
    for s in sessions:
        grouped.setdefault(s.key(by), []).append(s)
    order = sorted(grouped, key=lambda k: (MORPHOLOGY_ORDER.index(k) if by == "morphology" and k in MORPHOLOGY_ORDER else 99, k))
    groups = [Group(k, grouped[k]) for k in order]
    mixed = _mixed_settings(sessions)
    if mixed and not allow_mixed:
        detail = "; ".join(f"{name} " + " vs ".join(f"{v} ({', '.join(n)})" for v, n in values.items()) for name, values in mixed.items())
        raise UserError(
            f"the sessions' trials differ: {detail}",
            "compare sessions walked with the same trial settings, or pass --allow-mixed (their speeds then measure different trials)",
        )
    noisy_single = all(len(g.sessions) == 1 and not g.deterministic for g in groups)
    return Comparison(by, groups, "walks" if noisy_single else "sessions", sorted(mixed))


def _mixed_settings(sessions: list[Session]) -> dict[str, dict[Any, list[str]]]:
    out: dict[str, dict[Any, list[str]]] = {}
    for name in TRIAL_SETTINGS:
        values: dict[Any, list[str]] = {}
        for s in sessions:
            values.setdefault(getattr(s.settings, name), []).append(s.name)
        if len(values) > 1:
            out[name] = values
    return out


def trial_noise(comparison: Comparison) -> tuple[float, int, int] | None:
    """(sigma m/s, degrees of freedom, sessions) of the re-walks of one gait, pooled over the noisy sessions; None without 2 walks."""
    samples = [s.best.speed for g in comparison.groups for s in g.sessions if not s.deterministic and len(s.best.speed) >= 2]
    pooled = pooled_std(samples)
    return None if pooled is None else (pooled[0], pooled[1], len(samples))


# -- the outputs ----------------------------------------------------------------------------------


def _trial_text(s: SessionSettings) -> str:
    return f"{s.warmup_periods} warm-up + {s.periods} scored periods of {s.gait_period:g} s (duty {s.duty:g}), {s.tick_hz:g} Hz ticks"


def _short(folder: Path) -> str:
    parts = Path(folder).parts
    return "/".join(parts[-2:]) if len(parts) >= 2 else str(folder)


def _mean_std(x: np.ndarray, ddof: int = 1) -> tuple[float, float]:
    x = np.asarray(x, dtype=float)
    if not len(x):
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=ddof)) if len(x) >= 2 else math.nan


def _pm(x: np.ndarray, digits: int, ddof: int = 1) -> str:
    m, s = _mean_std(x, ddof)
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f}" if math.isnan(s) else f"{m:.{digits}f} +/- {s:.{digits}f}"


def _n(n: int, unit: str) -> str:
    """'1 walk', '3 walks', '1 session'."""
    return f"{n} {unit[:-1] if n == 1 and unit.endswith('s') else unit}"


def _csv(x: Any) -> Any:
    """A CSV cell: an empty cell for a missing number."""
    return "" if isinstance(x, float) and math.isnan(x) else x


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.0f} s"


def _time_spent(g: Group) -> str:
    sim = sum(s.trial_time_s for s in g.sessions if s.kind == "twin")
    rig = sum(s.trial_time_s for s in g.sessions if s.kind != "twin")
    parts = ([f"{_duration(rig)} rig"] if rig else []) + ([f"{_duration(sim)} simulated"] if sim else [])
    return " + ".join(parts) or "0 s"


def _ci_text(ci: tuple[float, float] | None, digits: int = 3) -> str:
    return "n/a (fewer than 2 values)" if ci is None else f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def table4_rows(c: Comparison) -> list[dict[str, Any]]:
    """Per group: the re-walked best's distance, time and speed (over its walks, or over sessions), trials and time spent."""
    out = []
    for g in c.groups:
        several = len(g.sessions) > 1
        if several:
            dist, speed, tm, n = g.session_means("distance"), g.session_means("speed"), np.array([s.best.time for s in g.sessions]), len(g.sessions)
        else:
            b = g.sessions[0].best
            dist, speed, tm, n = b.distance, b.speed, np.full(len(b.speed), b.time), len(b.speed)
        out.append(
            {
                "group": g.name,
                "sessions": len(g.sessions),
                "over": "sessions" if several else "walks",
                "n": n,
                "walks": sum(len(s.best.speed) for s in g.sessions),
                "source": ", ".join(sorted({s.best.source for s in g.sessions})),
                "distance": dist,
                "time": tm,
                "speed": speed,
                "valid": sum(s.valid for s in g.sessions),
                "invalid": sum(s.invalid for s in g.sessions),
                "checks": sum(s.checks for s in g.sessions),
                "rig_time_s": sum(s.trial_time_s for s in g.sessions if s.kind != "twin"),
                "simulated_time_s": sum(s.trial_time_s for s in g.sessions if s.kind == "twin"),
                "unfinished": [f"{s.name} ({s.generations_done}/{s.settings.gens} generations)" for s in g.sessions if not s.finished],
            }
        )
    return out


def table3_rows(c: Comparison) -> tuple[list[str], dict[str, dict[str, tuple[float, float, int, float, float, int]]]]:
    """Quantities (fitness, then genes in Table 1's order) and, per group: population mean, std, n; re-walked best mean, std, n (ddof 0)."""
    names = ["fitness"] + [g.name for g in genes(morphology("active"))]
    out: dict[str, dict[str, tuple[float, float, int, float, float, int]]] = {}
    for g in c.groups:
        row = {}
        for n in names:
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
            pm, ps = _mean_std(pop, 0)
            bm, bs = _mean_std(best, 0)
            row[n] = (pm, ps, len(pop), bm, bs, len(best))
        out[g.name] = row
    return names, out


def statistics(c: Comparison) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Per group: n, mean best speed and its bootstrap interval; per pair: the difference, its interval and the rank test."""
    per_group = [{"group": g.name, "n": len(x := g.sample(c.unit)), "mean": float(np.mean(x)), "ci": bootstrap_ci(x)} for g in c.groups]
    pairs = []
    for a, b in combinations(c.groups, 2):
        x, y = a.sample(c.unit), b.sample(c.unit)
        pairs.append({"a": a.name, "b": b.name, "difference": float(np.mean(x) - np.mean(y)), "ci": bootstrap_difference_ci(x, y), "test": rank_test(x, y)})
    return per_group, pairs


def power_text(c: Comparison) -> tuple[str, int | None]:
    noise = trial_noise(c)
    z = stats.norm.ppf(1 - ALPHA / 2) + stats.norm.ppf(POWER)
    if noise is None:
        why = "the twin is deterministic" if all(s.deterministic for g in c.groups for s in g.sessions) else "no session walked its best gait twice"
        examples = ", ".join(f"{rewalks_for_difference(s)} at sigma {s} m/s" for s in (0.01, 0.02, 0.05))
        return (
            f"Trial noise: not measured ({why}). Re-walks per group for a difference of {DELTA_SPEED} m/s (alpha {ALPHA}, power {POWER}): "
            f"n = 2 x {z:.3f}^2 x sigma^2 / {DELTA_SPEED}^2, e.g. {examples}."
        ), None
    sigma, dof, k = noise
    n = rewalks_for_difference(sigma)
    return (
        f"Trial noise: sigma = {sigma:.4f} m/s (pooled std of re-walks of one gait, {dof} degrees of freedom from {k} sessions). "
        f"To detect a difference of {DELTA_SPEED} m/s at alpha {ALPHA} and power {POWER}: n = 2 x {z:.3f}^2 x {sigma:.4f}^2 / {DELTA_SPEED}^2 "
        f"= {n} re-walks per group (normal approximation; the rank test also needs at least {walks_needed()} per group)."
    ), n


def markdown(c: Comparison, files: dict[str, Path]) -> str:
    t4 = table4_rows(c)
    names, t3 = table3_rows(c)
    per_group, pairs = statistics(c)
    unit = "walks" if c.unit == "walks" else "sessions"
    lines = [f"# Comparison by {c.by}: {', '.join(g.name for g in c.groups)}", ""]
    if c.mixed:
        lines += [f"**Mixed trial settings** ({', '.join(c.mixed)} differ; compared with --allow-mixed): the speeds measure different trials.", ""]
    lines += [
        "## Sessions",
        "",
        "| group | session | walked on | optimizer | seed | generations | best gait's walks | speed (m/s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for g in c.groups:
        for s in g.sessions:
            done = f"{s.generations_done}/{s.settings.gens}" + ("" if s.finished else " (unfinished)")
            walked = f"{_n(len(s.best.speed), 'walks')} ({s.best.source})"
            lines.append(f"| {g.name} | {s.name} | {s.kind} | {s.settings.optimizer} | {s.settings.seed} | {done} | {walked} | {_pm(s.best.speed, 3)} |")
    notes = sorted({f"{s.best.source}: {s.best.note}" for g in c.groups for s in g.sessions if s.best.note})
    lines += [""] + [f"- {n}" for n in notes] + ([""] if notes else [])
    trials = {_trial_text(s.settings): None for g in c.groups for s in g.sessions}
    if c.mixed:
        lines += [
            "Trials (they differ): " + "; ".join(f"{g.name}: " + ", ".join(sorted({_trial_text(s.settings) for s in g.sessions})) for g in c.groups) + ".",
            "",
        ]
    else:
        lines += [f"Trials: {next(iter(trials))}.", ""]

    lines += [
        "## Table 4: the re-walked best gait",
        "",
        "| group | sessions | over | distance (m) | time (s) | speed (m/s) | trials (valid / invalid / checks) | time spent |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r, g in zip(t4, c.groups):
        lines.append(
            f"| {r['group']} | {r['sessions']} | {_n(r['n'], r['over'])} | {_pm(r['distance'], 3)} | {_pm(r['time'], 1)} | {_pm(r['speed'], 3)} | "
            f"{r['valid']} / {r['invalid']} / {r['checks']} | {_time_spent(g)} |"
        )
    if c.by == "morphology" and any(g.name in PAPER_TABLE4 for g in c.groups):
        for g in c.groups:
            if g.name in PAPER_TABLE4:
                d, t, v = PAPER_TABLE4[g.name]
                lines.append(f"| paper: {g.name} | | 1 walk | {d:.2f} | {t:.2f} | {v:.2f} | | |")
    lines += [
        "",
        "Mean +/- sample std (ddof 1). A walk's time is its scored part (scored periods x gait period; the paper timed a fixed distance). "
        "Over sessions: each session by the mean of its best gait's walks.",
    ]
    unfinished = [u for r in t4 for u in r["unfinished"]]
    if unfinished:
        lines += ["", "Unfinished sessions, compared on what they have: " + ", ".join(unfinished) + "."]

    lines += [
        "",
        "## Table 3: final population and re-walked bests",
        "",
        "Mean and std (ddof 0) over the pooled final populations of each group's sessions "
        f"({', '.join(sorted({s.population_label for g in c.groups for s in g.sessions}))}), and over the re-walked bests ({unit}).",
        "",
        "| | " + " | ".join(f"{g.name} population | {g.name} re-walked best" for g in c.groups) + " |",
        "|---" * (2 * len(c.groups) + 1) + "|",
    ]
    for n in names:
        cells = []
        for g in c.groups:
            q = t3[g.name].get(n)
            cells.append(
                "- | -" if q is None else " | ".join(f"{m:.2f}" if k < 2 else f"{m:.2f} +/- {s:.2f}" for m, s, k in ((q[0], q[1], q[2]), (q[3], q[4], q[5])))
            )
        if any(t3[g.name].get(n) for g in c.groups):
            lines.append(f"| {n} | " + " | ".join(cells) + " |")

    lines += [
        "",
        "## Statistics of the best speed",
        "",
        f"Unit compared: {c.unit_text}.",
        "",
        "| group | n | mean best speed (m/s) | bootstrap 95 % CI |",
        "|---|---|---|---|",
    ]
    lines += [f"| {r['group']} | {_n(r['n'], unit)} | {r['mean']:.3f} | {_ci_text(r['ci'])} |" for r in per_group]
    if pairs:
        lines += ["", "| difference | n | mean difference (m/s) | bootstrap 95 % CI | Mann-Whitney U (two-sided) |", "|---|---|---|---|---|"]
        lines += [
            f"| {p['a']} - {p['b']} | {p['test'].n1} vs {p['test'].n2} {unit} | {p['difference']:+.3f} | {_ci_text(p['ci'])} | {p['test'].describe(unit)} |"
            for p in pairs
        ]
    lines += [
        "",
        f"Bootstrap: scipy's percentile bootstrap of the mean, {N_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}; with few values its interval is too narrow, "
        f"read it beside the rank test. A rank test of n1 against n2 values cannot give p below 2 / C(n1 + n2, n1).",
        "",
        power_text(c)[0],
    ]

    pred = [(g, np.vstack([s.predictions for s in g.sessions])) for g in c.groups]
    lines += ["", "## Twin predictions against measurements", ""]
    if any(len(p) for _, p in pred):
        lines += [
            "| group | trials with a prediction | predicted speed (m/s) | measured speed (m/s) | measured - predicted (m/s) "
            "| best gait: predicted / re-walked (m/s) |",
            "|---|---|---|---|---|---|",
        ]
        for g, p in pred:
            bests = [(s.best.predicted_speed, float(np.mean(s.best.speed))) for s in g.sessions if s.best.predicted_speed is not None]
            best_txt = ", ".join(f"{a:.3f} / {b:.3f}" for a, b in bests) or "-"
            if len(p):
                lines.append(f"| {g.name} | {len(p)} | {_pm(p[:, 0], 3)} | {_pm(p[:, 1], 3)} | {_pm(p[:, 1] - p[:, 0], 3)} | {best_txt} |")
            else:
                lines.append(f"| {g.name} | 0 | - | - | - | {best_txt} |")
    else:
        lines += ["No trial of these sessions carries a twin prediction (extra predicted_speed)."]

    lines += ["", "## Files", ""] + [f"- {k}: {v.name}" for k, v in files.items()]
    if "best_so_far.png" in files:
        lines += ["", "![best speed so far](best_so_far.png)", "", "![re-walk spread](rewalk_spread.png)"]
    return "\n".join(lines) + "\n"


def write_csvs(c: Comparison, out: Path) -> dict[str, Path]:
    files = {k: out / k for k in ("table4.csv", "sessions.csv", "walks.csv", "table3.csv", "stats.csv")}
    with open(files["table4.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "group",
                "sessions",
                "over",
                "n",
                "walks",
                "source",
                "distance_mean_m",
                "distance_std_m",
                "time_mean_s",
                "time_std_s",
                "speed_mean_m_s",
                "speed_std_m_s",
                "trials_valid",
                "trials_invalid",
                "checks",
                "rig_time_s",
                "simulated_time_s",
                "unfinished",
            ]
        )
        for r in table4_rows(c):
            w.writerow(
                [
                    _csv(x)
                    for x in (
                        r["group"],
                        r["sessions"],
                        r["over"],
                        r["n"],
                        r["walks"],
                        r["source"],
                        *_mean_std(r["distance"]),
                        *_mean_std(r["time"]),
                        *_mean_std(r["speed"]),
                        r["valid"],
                        r["invalid"],
                        r["checks"],
                        r["rig_time_s"],
                        r["simulated_time_s"],
                        "; ".join(r["unfinished"]),
                    )
                ]
            )
    with open(files["sessions.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "group",
                "session",
                "kind",
                "morphology",
                "optimizer",
                "seed",
                "generations_done",
                "generations",
                "best_source",
                "walks",
                "fitness_mean",
                "fitness_std",
                "distance_mean_m",
                "distance_std_m",
                "speed_mean_m_s",
                "speed_std_m_s",
                "trials_valid",
                "trials_invalid",
                "checks",
                "trial_time_s",
            ]
        )
        for g in c.groups:
            for s in g.sessions:
                b = s.best
                w.writerow(
                    [
                        _csv(x)
                        for x in (
                            g.name,
                            str(s.folder),
                            s.kind,
                            s.settings.morphology,
                            s.settings.optimizer,
                            s.settings.seed,
                            s.generations_done,
                            s.settings.gens,
                            b.source,
                            len(b.speed),
                            *_mean_std(b.fitness),
                            *_mean_std(b.distance),
                            *_mean_std(b.speed),
                            s.valid,
                            s.invalid,
                            s.checks,
                            s.trial_time_s,
                        )
                    ]
                )
    with open(files["walks.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["group", "session", "source", "walk", "fitness", "distance_m", "time_s", "speed_m_s"])
        for g in c.groups:
            for s in g.sessions:
                b = s.best
                w.writerows([g.name, str(s.folder), b.source, i + 1, f, d, b.time, v] for i, (f, d, v) in enumerate(zip(b.fitness, b.distance, b.speed)))
    names, t3 = table3_rows(c)
    with open(files["table3.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["group", "quantity", "population_mean", "population_std", "population_n", "best_mean", "best_std", "best_n"])
        for g in c.groups:
            w.writerows([g.name, n, *map(_csv, t3[g.name][n])] for n in names if n in t3[g.name])
    per_group, pairs = statistics(c)
    with open(files["stats.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["what", "group_a", "group_b", "unit", "n_a", "n_b", "estimate_m_s", "ci_low_m_s", "ci_high_m_s", "mann_whitney_u", "p_two_sided", "verdict"]
        )
        for r in per_group:
            lo, hi = r["ci"] or ("", "")
            w.writerow(["mean best speed", r["group"], "", c.unit, r["n"], "", r["mean"], lo, hi, "", "", ""])
        for p in pairs:
            lo, hi = p["ci"] or ("", "")
            t = p["test"]
            w.writerow(
                [
                    "difference of mean best speed",
                    p["a"],
                    p["b"],
                    c.unit,
                    t.n1,
                    t.n2,
                    p["difference"],
                    lo,
                    hi,
                    t.u,
                    "" if t.p is None else t.p,
                    t.describe(c.unit),
                ]
            )
    pred = [(g, s) for g in c.groups for s in g.sessions if len(s.predictions)]
    if pred:
        files["predictions.csv"] = out / "predictions.csv"
        with open(files["predictions.csv"], "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["group", "session", "predicted_speed_m_s", "measured_speed_m_s"])
            for g, s in pred:
                w.writerows([g.name, str(s.folder), a, b] for a, b in s.predictions)
    return files


def _figure(width: float = 7.0, height: float = 4.5, cols: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(1, cols, squeeze=False)[0]


def write_plots(c: Comparison, out: Path) -> dict[str, Path]:
    """best_so_far.png (best speed so far against trials and trial time, one line per session) and rewalk_spread.png."""
    fig, (a, b) = _figure(12.0, 4.5, 2)
    for i, g in enumerate(c.groups):
        for k, s in enumerate(g.sessions):
            label = g.name if k == 0 else None
            a.step(s.curve_trials, s.curve_speed, where="post", color=f"C{i}", alpha=0.8, label=label)
            b.step(s.curve_time_s / 60.0, s.curve_speed, where="post", color=f"C{i}", alpha=0.8, label=label)
    a.set(xlabel="trials (attempts)", ylabel="best speed so far (m/s)", title="best speed so far")
    b.set(xlabel="trial time (min; simulated for the twin)", ylabel="best speed so far (m/s)", title="against time spent")
    for ax in (a, b):
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    curve = out / "best_so_far.png"
    fig.savefig(curve)

    fig, (ax,) = _figure()
    for i, g in enumerate(c.groups):
        n = len(g.sessions)
        for k, s in enumerate(g.sessions):
            x0 = i + (k - (n - 1) / 2) * (0.6 / max(n, 1))
            jitter = np.linspace(-0.03, 0.03, len(s.best.speed)) if len(s.best.speed) > 1 else np.zeros(1)
            ax.plot(x0 + jitter, s.best.speed, ".", color=f"C{i}", alpha=0.6)
            ax.plot([x0], [np.mean(s.best.speed)], "_", color=f"C{i}", ms=14, mew=2)
        x = g.sample(c.unit)
        m, sd = _mean_std(x)
        ax.errorbar([i + 0.38], [m], yerr=[0.0 if math.isnan(sd) else sd], fmt="o", color="k", capsize=4)
    ax.set_xticks(range(len(c.groups)), [g.name for g in c.groups])
    ax.set(ylabel="speed (m/s)", title=f"walks of the best gaits (dots), session means (bars), group mean +/- std over {c.unit} (black)")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    spread = out / "rewalk_spread.png"
    fig.savefig(spread)
    return {"best_so_far.png": curve, "rewalk_spread.png": spread}


def write_comparison(c: Comparison, out: Path) -> dict[str, Path]:
    """Every file of the comparison into ``out`` (created); compare.md last, listing the others."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is a file", "give a folder for the comparison's tables and plots")
    out.mkdir(parents=True, exist_ok=True)
    files = write_csvs(c, out)
    files.update(write_plots(c, out))
    md = out / "compare.md"
    md.write_text(markdown(c, files))
    return {"compare.md": md, **files}


def run_compare(paths: Sequence[Path], out: Path | None = None, by: str = "morphology", allow_mixed: bool = False) -> int:
    """``hilgait compare``: compare, write the files, print Table 4 and the statistics."""
    c = compare(paths, by, allow_mixed)
    out = out or Path(f"compare-{time.strftime('%Y%m%d-%H%M%S')}")
    files = write_comparison(c, out)
    text = files["compare.md"].read_text()
    start = text.index("## Table 4")
    stop = text.index("## Table 3")
    stats_start = text.index("## Statistics")
    print(text[start:stop] + text[stats_start : text.index("## Twin predictions")].rstrip())
    print(f"\ncomparison: {files['compare.md']}\nfiles: {', '.join(p.name for k, p in files.items() if k != 'compare.md')} in {out}")
    return 0
