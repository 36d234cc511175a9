"""Identify the twin from trial logs: CMA-ES over a few physical constants so that the twin, replaying each
logged trial's goals, walks as the rig did (``hilgait twin fit``).

Replay (``replay``): the twin is rebuilt at rest in the trial's logged start
pose (``TwinRobot.reset(q0)``), then each tick's logged goal is commanded at its
logged time on the twin's clock; the twin's joints are taken at every tick and
interpolated to each logged read time, its hub arc at the scored periods'
boundaries.

Loss of one trial (``trial_loss``), replaying the warm-up and the first
``periods`` scored periods (all of them in validation)::

    L = w_q (rms_q / 2 deg)^2 + w_d (rms_d / 1 cm)^2

``rms_q``: the RMS over joints and logged reads of twin minus logged position
(rad; missing reads left out); ``rms_d``: the RMS over the replayed periods of
twin minus logged hub distance per period (m). 2 degrees is ~7 servo ticks, a
tracking error the eye sees; 1 cm a period is a speed error of 0.01 m/s at
the default 1 s period, a tenth of a slow gait's speed. ``w_q = w_d = 1``
(``weights``). The fit minimizes the mean over training trials.

Parameters are searched in [0, 1] per parameter (``FIT_RANGES``: linear, or
logarithmic where the constant spans decades), from the base physics' values,
with pycma (bounded, seeded through its ``randn``, quiet). Budget: ``evaluations``
candidate twins, each replaying every training trial once.

Validation (``validate``) on held-out gaits (``split_by_genome``: every walk of a
genome goes to the same side; a seeded ``holdout`` fraction, at least 3
genomes, is held out): the twin's speed over all scored periods when it
replays each held-out trial's goals, against the measured speed: median
absolute error (m/s), median relative error for gaits faster than 0.1 m/s,
Spearman rank correlation, joint-tracking RMS (deg); and the rig's own
repeatability from genomes walked more than once (Spearman of walk 1 vs walk 2).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy.stats import spearmanr

from hilgait.errors import UserError
from hilgait.gait.controller import joint_trajectory
from hilgait.morphology import Morphology, morphology
from hilgait.sim_twin.evaluate import RealityEvaluator
from hilgait.sim_twin.physics import RANGES, SERVO_LAWS, TwinPhysics
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trials.trial.log import LogError, TrialRecord, load_log, recorder_for, trial_header
from hilgait.trials.trial.loop import run_trial
from hilgait.trials.trial.outcome import Outcome
from hilgait.trials.trial.plan import TrialConfig

AX18_PARAMS = ("ax18.compliance_slope_ticks", "ax18.compliance_margin_ticks", "ax18.punch_fraction", "ax18.backlash_deg", "ax18.latency_s")
STIFF_PARAMS = ("stiff.position_gain",)
BODY_PARAMS = ("masses.body_scale", "contact.ground_friction", "hub.yaw_coulomb_nm")
DEFAULT_PARAMS = (*AX18_PARAMS, *BODY_PARAMS)

# (low, high, log scale): where the fit looks (inside physics.RANGES); keys not listed use RANGES, linear
FIT_RANGES: dict[str, tuple[float, float, bool]] = {
    "ax18.compliance_slope_ticks": (4.0, 128.0, True),
    "ax18.compliance_margin_ticks": (0.0, 8.0, False),
    "ax18.punch_fraction": (0.0, 0.3, False),
    "ax18.backlash_deg": (0.0, 3.0, False),
    "ax18.latency_s": (0.0, 0.04, False),
    "stiff.position_gain": (0.02, 2.0, True),
    "stiff.velocity_gain": (0.1, 3.0, True),
    "masses.body_scale": (0.5, 2.0, True), "masses.beam_scale": (0.5, 2.0, True), "masses.thigh_scale": (0.5, 2.0, True),
    "masses.shank_scale": (0.5, 2.0, True), "masses.foot_scale": (0.5, 2.0, True),
    "contact.ground_friction": (0.2, 1.5, True),
    "hub.yaw_coulomb_nm": (0.0, 0.3, False), "hub.yaw_viscous_nm_s": (0.0, 0.3, False), "hub.pitch_coulomb_nm": (0.0, 0.3, False),
    "servo_model.armature_kg_m2": (1e-4, 1e-2, True), "servo_model.damping_nm_s": (0.02, 1.0, True),
}
SIGMA_Q_RAD = math.radians(2.0)  # loss scale of the joint-tracking RMS
SIGMA_D_M = 0.01  # loss scale of the per-period distance RMS
TIME_SLACK_S = 1e-5  # float32 times (~2 us off at 15 s) must not push a tick on the physics grid one step late
MIN_HOLDOUT = 3  # held-out genomes, at least
FAST_GAIT = 0.1  # m/s: relative errors only for gaits faster than this


class FitError(UserError):
    """A fit that cannot be made from these logs (nothing is written)."""


def make_twin(morph: Morphology, physics: TwinPhysics = TwinPhysics()) -> TwinRobot:
    """A twin of ``morph`` with ``physics``."""
    return TwinRobot(morph, physics=physics)


class LoggedReality:
    """The fast "reality" path with trial logs: ``RealityEvaluator``'s trials (numbered, drawn per trial), each
    walked with a ``TickRecorder``, as an ``Evaluator`` whose outcomes carry their log (a session journals it)."""

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), physics: TwinPhysics = TwinPhysics(), first_trial: int = 1) -> None:
        self.reality = RealityEvaluator(morphology_name, config, physics, first_trial)
        self.config = config

    def walk(self, genome: np.ndarray) -> Outcome:
        """One trial on the reality rig: its result and its log (``Outcome.log``; the header as a rig's, the result in it)."""
        ev = self.reality
        k = ev.next_trial
        ev.next_trial = k + 1
        twin = ev.twin
        genome = np.asarray(genome, dtype=float)
        twin.reset(joint_trajectory(genome, ev.morphology, np.zeros(1), self.config.timing).q[0], k)
        rec = recorder_for(ev.morphology.name, self.config)
        with twin:
            result = run_trial(twin, twin.odometer, genome, self.config, rec)
        header = {
            **trial_header(ev.morphology.name, self.config, genome), "valid": True, "reason": None, "result": result.to_dict(),
            "source": {"robot": "reality", "trial": k},
        }
        return Outcome(result, log=rec.record(header))

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            yield self.walk(g)

    def close(self) -> None:
        self.reality.close()


# -- parameters -----------------------------------------------------------------------
def fit_range(key: str) -> tuple[float, float, bool]:
    if key in FIT_RANGES:
        return FIT_RANGES[key]
    lo, hi = RANGES[key]
    return lo, hi, False


def check_params(params: Sequence[str], servo: str) -> tuple[str, ...]:
    """The parameters to fit for the ``servo`` law (its own law's parameters only), refused when unknown."""
    out = []
    for p in params:
        if p not in RANGES:
            raise FitError(f"--params: {p!r} is not a twin parameter; known: {', '.join(sorted(RANGES))}")
        law = p.partition(".")[0]
        if law in SERVO_LAWS and law != servo:
            continue  # the other law's constants do not act on this one
        if p not in out:
            out.append(p)
    if not out:
        raise FitError(f"--params: none of {', '.join(params)} acts on the {servo} servo law")
    return tuple(out)


def params_for(servo: str, params: Sequence[str] | None) -> tuple[str, ...]:
    """The default subset for a law (the ax18 law's five constants, or the stiff law's gain, plus the body's), or the given ones."""
    if params is None:
        params = (*(AX18_PARAMS if servo == "ax18" else STIFF_PARAMS), *BODY_PARAMS)
    return check_params(params, servo)


def to_unit(key: str, value: float) -> float:
    lo, hi, log = fit_range(key)
    v = min(max(value, lo), hi)
    if log:
        return (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (v - lo) / (hi - lo)


def from_unit(key: str, x: float) -> float:
    lo, hi, log = fit_range(key)
    x = min(max(float(x), 0.0), 1.0)
    return math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))) if log else lo + x * (hi - lo)


def physics_value(physics: TwinPhysics, key: str) -> float:
    section, _, name = key.partition(".")
    return float(getattr(getattr(physics, section), name))


def candidate(base: TwinPhysics, params: Sequence[str], x: np.ndarray) -> TwinPhysics:
    return base.with_values(**{k: from_unit(k, v) for k, v in zip(params, x)})


# -- replay ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Replay:
    """The twin's run of one log's goals: tracking and distance against the log."""

    q_sq: float  # sum of squared position errors (rad^2) over the finite logged reads
    q_n: int  # how many reads
    period_distance: np.ndarray  # m, the twin's hub distance per replayed scored period
    logged_distance: np.ndarray  # m, the log's

    @property
    def q_rms(self) -> float:
        return math.sqrt(self.q_sq / self.q_n) if self.q_n else math.nan

    @property
    def d_rms(self) -> float:
        e = self.period_distance - self.logged_distance
        return float(np.sqrt(np.mean(e**2))) if len(e) else math.nan


def replay(twin: TwinRobot, rec: TrialRecord, periods: int | None = None) -> Replay:
    """Command ``rec``'s goals on ``twin`` from rest at its start pose, through the warm-up and ``periods`` scored periods (None: all)."""
    bounds = rec.boundaries()
    if periods is not None:
        bounds = bounds[: periods + 1]
    last = int(bounds[-1])
    t = rec.t[: last + 1].astype(float)
    goal = rec.goal.astype(float)
    twin.reset(rec.start_pose())
    j = len(rec.joint_names)
    q = np.empty((last + 1, j))
    arc = np.empty(last + 1)
    with twin:
        hold = twin.commanded.goal.copy()
        for k in range(last + 1):
            twin.step_until(t[k] - t[0] - TIME_SLACK_S)
            q[k] = twin.read().position
            arc[k] = twin.odometer.read().arc
            if k < last:
                g = goal[k]
                hold = np.where(np.isfinite(g), g, hold)
                twin.write(hold)
    # the twin's joints at each logged read time (linear between its ticks)
    tt = t - t[0]
    lq, lt = rec.q[: last + 1].astype(float), rec.q_t[: last + 1].astype(float) - t[0]
    err_sq, n = 0.0, 0
    for i in range(j):
        ok = np.isfinite(lq[:, i]) & np.isfinite(lt[:, i])
        if ok.any():
            e = np.interp(lt[ok, i], tt, q[:, i]) - lq[ok, i]
            err_sq += float(np.sum(e**2))
            n += int(ok.sum())
    logged = rec.arc.astype(float)
    return Replay(err_sq, n, np.diff(arc[bounds]), np.diff(logged[bounds]))


def trial_loss(r: Replay, weights: tuple[float, float] = (1.0, 1.0)) -> float:
    """w_q (rms_q / 2 deg)^2 + w_d (rms_d / 1 cm)^2 (the module docstring)."""
    wq, wd = weights
    q = 0.0 if not r.q_n else (r.q_rms / SIGMA_Q_RAD) ** 2
    d = 0.0 if not len(r.period_distance) else (r.d_rms / SIGMA_D_M) ** 2
    return wq * q + wd * d


# -- workers ----------------------------------------------------------------------------
_RECORDS: list[TrialRecord] = []
_TWIN: dict[str, Any] = {"key": None, "twin": None}


def _init_worker(records: list[TrialRecord]) -> None:
    global _RECORDS
    _RECORDS = records
    try:
        os.nice(5)
    except OSError:
        pass


def _physics_key(physics: TwinPhysics) -> str:
    d = physics.to_dict()
    d.pop("fit", None)
    return json.dumps(d, sort_keys=True)


def _worker_twin(morph_name: str, physics: TwinPhysics) -> TwinRobot:
    key = morph_name + _physics_key(physics)
    if _TWIN["key"] != key:
        if _TWIN["twin"] is not None:
            _TWIN["twin"].close()
        _TWIN["twin"], _TWIN["key"] = make_twin(morphology(morph_name), physics), key
    return _TWIN["twin"]


def _replay_task(task: tuple[TwinPhysics, int, int | None]) -> Replay:
    physics, index, periods = task
    rec = _RECORDS[index]
    return replay(_worker_twin(rec.morphology, physics), rec, periods)


class Replayer:
    """Replays (physics, trial) pairs: in a spawned process pool (each worker holds the logs once), or here for one worker."""

    def __init__(self, records: Sequence[TrialRecord], workers: int = 1) -> None:
        self.records = list(records)
        self.workers = max(1, workers)
        self._pool = None
        if self.workers > 1:
            self._pool = multiprocessing.get_context("spawn").Pool(self.workers, initializer=_init_worker, initargs=(self.records,))
        else:
            _init_worker(self.records)

    def run(self, tasks: Sequence[tuple[TwinPhysics, int, int | None]], done: Callable[[int], None] | None = None) -> list[Replay]:
        """Replay every task in order; ``done(n)`` after each finished one."""
        out: list[Replay] = []
        if self._pool is None:
            for task in tasks:
                out.append(_replay_task(task))
                if done:
                    done(1)
            return out
        chunk = max(1, len(tasks) // (4 * self.workers))
        for r in self._pool.imap(_replay_task, tasks, chunksize=chunk):
            out.append(r)
            if done:
                done(1)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        elif _TWIN["twin"] is not None:
            _TWIN["twin"].close()
            _TWIN["twin"], _TWIN["key"] = None, None

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- logs, split, validation -----------------------------------------------------------------
def collect_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Log files from files and folders: a session folder (its ``logs/*.npz``), an export folder (``*.json``), or single files."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted((p / "logs").glob("*.npz")) if (p / "logs").is_dir() else []
            found = found or sorted(p.glob("*.npz")) or sorted(p.glob("*.json"))
            if not found:
                raise FitError(f"{p}: no trial logs in it (a session folder's logs/*.npz, or exported *.json + *.csv)")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise LogError(f"trial log {p}: no such file or folder")
    return out


def load_logs(paths: Sequence[Path]) -> tuple[list[TrialRecord], list[Path], list[str]]:
    """The valid, complete logs of one morphology (refused, naming the file, when another's is among them); notes on what was skipped."""
    records: list[TrialRecord] = []
    used: list[Path] = []
    notes: list[str] = []
    skipped = 0
    for path in paths:
        rec = load_log(path)
        if not rec.valid:
            skipped += 1
            continue
        if records and rec.morphology != records[0].morphology:
            raise FitError(f"trial log {path}: a {rec.morphology} robot's log among {records[0].morphology} logs ({used[0]})", "fit one morphology at a time")
        records.append(rec)
        used.append(path)
    if skipped:
        notes.append(f"{skipped} logs of invalid trials left out")
    return records, used, notes


def genome_groups(records: Sequence[TrialRecord]) -> list[list[int]]:
    """Indices of the records walking the same genome (a log without one is a group of its own), in first-walk order."""
    groups: dict[Any, list[int]] = {}
    for i, r in enumerate(records):
        g = r.genome
        key = ("log", i) if g is None else tuple(np.round(g, 9))
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def split_by_genome(records: Sequence[TrialRecord], holdout: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, test) record indices: a seeded ``holdout`` fraction of the genomes (at least 3) held out with all their walks."""
    groups = genome_groups(records)
    order = np.random.default_rng(seed).permutation(len(groups))
    n_test = max(MIN_HOLDOUT, round(holdout * len(groups)))
    test = sorted(i for g in order[:n_test] for i in groups[g])
    train = sorted(i for g in order[n_test:] for i in groups[g])
    return train, test


def required_genomes(n_params: int) -> int:
    """Genomes a fit of ``n_params`` needs: 2 per parameter to train on, plus the held-out ones."""
    return 2 * n_params + MIN_HOLDOUT


def speed_of(r: Replay, rec: TrialRecord) -> float:
    cfg = rec.trial_config()
    return float(np.sum(r.period_distance) / (len(r.period_distance) * cfg.timing.period))


def metrics(predicted: np.ndarray, measured: np.ndarray, q_rms: np.ndarray) -> dict[str, float]:
    """Speed errors and ranks of predicted against measured (m/s), and joint tracking (deg)."""
    err = np.abs(predicted - measured)
    fast = measured > FAST_GAIT
    out = {
        "median_abs_speed_error_m_s": float(np.median(err)),
        "median_rel_speed_error_fast": float(np.median(err[fast] / measured[fast])) if fast.any() else math.nan,
        "fast_gaits": int(fast.sum()),
        "spearman": _spearman(predicted, measured),
        "joint_rms_deg": float(np.degrees(np.sqrt(np.nanmean(q_rms**2)))),
    }
    return out


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(spearmanr(a, b).statistic)


def repeatability(records: Sequence[TrialRecord]) -> dict[str, float]:
    """The rig's own spread: Spearman of walk 1 vs walk 2 of the genomes walked at least twice, and their median |difference|."""
    pairs = [(records[g[0]].measured_speed, records[g[1]].measured_speed) for g in genome_groups(records) if len(g) >= 2]
    if not pairs:
        return {"rewalked_genomes": 0}
    a = np.array(pairs)
    return {
        "rewalked_genomes": len(pairs), "spearman_walk1_walk2": _spearman(a[:, 0], a[:, 1]),
        "median_abs_diff_m_s": float(np.median(np.abs(a[:, 0] - a[:, 1]))),
    }


def validate(
    replayer: Replayer, physics: TwinPhysics, test: Sequence[int], weights: tuple[float, float] = (1.0, 1.0),
    progress: Progress | None = None, what: str = "twin",
) -> dict[str, Any]:
    """Full-length replays of the held-out trials: speed errors, Spearman, joint RMS and the loss."""
    if progress is not None:
        progress.start(f"validating the {what} on {len(test)} held-out trials", len(test))
    reps = replayer.run([(physics, i, None) for i in test], None if progress is None else progress.advance)
    recs = [replayer.records[i] for i in test]
    pred = np.array([speed_of(r, rec) for r, rec in zip(reps, recs)])
    meas = np.array([rec.measured_speed for rec in recs])
    out: dict[str, Any] = metrics(pred, meas, np.array([r.q_rms for r in reps]))
    out["loss"] = float(np.mean([trial_loss(r, weights) for r in reps]))
    out["predicted_m_s"] = pred.tolist()
    out["measured_m_s"] = meas.tolist()
    return out


# -- the fit ------------------------------------------------------------------------------
@dataclass(frozen=True)
class FitSpec:
    """What to fit and how much to spend (``hilgait twin fit`` flags)."""

    servo: str = "ax18"  # "stiff" | "ax18" | "both" (each fitted, the better one on held-out trials kept)
    params: tuple[str, ...] | None = None  # None: the law's default subset (``params_for``)
    evaluations: int = 120  # candidate twins per law (CMA-ES evaluations): 50 trials fit in ~3-4 min on 2 cores (docs/benchmarks.md)
    periods: int = 4  # scored periods replayed per training trial (validation replays all)
    holdout: float = 0.3  # fraction of genomes held out for validation
    seed: int = 1
    workers: int = 2
    sigma0: float = 0.3  # CMA-ES initial step, in the [0, 1] parameter box
    popsize: int | None = None  # None: pycma's 4 + 3 ln(n)
    weights: tuple[float, float] = (1.0, 1.0)  # (w_q, w_d) of the loss

    def __post_init__(self) -> None:
        if self.servo not in (*SERVO_LAWS, "both"):
            raise FitError(f"--servo: {self.servo!r} is not one of stiff, ax18, both")
        if self.evaluations < 2:
            raise FitError(f"--evaluations must be >= 2, got {self.evaluations}")
        if self.periods < 1:
            raise FitError(f"--periods must be >= 1, got {self.periods}")
        if not 0.0 < self.holdout < 1.0:
            raise FitError(f"--holdout must be a fraction in (0, 1), got {self.holdout}")
        if self.workers < 1:
            raise FitError(f"--workers must be >= 1, got {self.workers}")

    def laws(self) -> tuple[str, ...]:
        return SERVO_LAWS if self.servo == "both" else (self.servo,)


@dataclass
class LawFit:
    servo: str
    params: tuple[str, ...]
    physics: TwinPhysics
    train_loss_start: float
    train_loss: float
    evaluations: int
    validation: dict[str, Any] = field(default_factory=dict)


@dataclass
class FitReport:
    physics: TwinPhysics  # the better law's fitted physics, its [fit] provenance filled
    laws: list[LawFit]
    default: dict[str, Any]  # validation of the base (default) twin
    repeatability: dict[str, float]
    train: list[int]
    test: list[int]
    wall_time_s: float
    notes: list[str]


class Progress(Protocol):
    """What a fit reports as it goes: a stage of ``total`` replays, then each replay done."""

    def start(self, what: str, total: int) -> None: ...

    def advance(self, n: int = 1) -> None: ...


def _cma(x0: np.ndarray, sigma0: float, seed: int, popsize: int | None, evaluations: int) -> Any:
    import cma  # a heavy import (~1 s), only when fitting (as optimizer/cmaes.py does)

    rng = np.random.default_rng(seed)
    opts: dict[str, Any] = {
        "bounds": [0.0, 1.0], "randn": lambda *shape: rng.standard_normal(shape), "verbose": -9, "verb_log": 0, "verb_disp": 0,
        "maxfevals": evaluations, "seed": seed,
    }
    if popsize:
        opts["popsize"] = popsize
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cma.CMAEvolutionStrategy(x0.tolist(), sigma0, opts)


def fit_law(
    replayer: Replayer, base: TwinPhysics, servo: str, params: tuple[str, ...], train: Sequence[int], spec: FitSpec, progress: Progress | None = None,
) -> LawFit:
    """CMA-ES over ``params`` of the ``servo`` law: minimize the mean training loss within ``spec.evaluations`` candidates."""
    start = base.with_values(servo=servo)
    x0 = np.array([to_unit(k, physics_value(start, k)) for k in params])

    def losses(xs: list[np.ndarray]) -> list[float]:
        tasks = [(candidate(start, params, x), i, spec.periods) for x in xs for i in train]
        reps = replayer.run(tasks, None if progress is None else progress.advance)
        per = np.array([trial_loss(r, spec.weights) for r in reps]).reshape(len(xs), len(train))
        return per.mean(axis=1).tolist()

    if progress is not None:
        progress.start(f"fitting the {servo} law ({len(params)} parameters, {spec.evaluations} twins x {len(train)} trials)", spec.evaluations * len(train))
    first = losses([x0])[0]
    best_x, best_f, used = x0, first, 1
    es = _cma(x0, spec.sigma0, spec.seed, spec.popsize, spec.evaluations - 1)
    while used < spec.evaluations and not es.stop():
        xs = [np.clip(np.asarray(x, dtype=float), 0.0, 1.0) for x in es.ask()]
        xs = xs[: spec.evaluations - used]
        fs = losses(xs)
        used += len(xs)
        if len(xs) == es.popsize:
            es.tell(xs, fs)
        k = int(np.argmin(fs))
        if fs[k] < best_f:
            best_x, best_f = xs[k], fs[k]
    return LawFit(servo, params, candidate(start, params, best_x), first, best_f, used)


def fit(
    records: Sequence[TrialRecord], sources: Sequence[str], spec: FitSpec = FitSpec(), base: TwinPhysics = TwinPhysics(), progress: Progress | None = None,
) -> FitReport:
    """Fit the twin to ``records`` (one morphology), validate default and fitted on held-out genomes; nothing is written.

    Refuses (``FitError``) too few genomes for the parameters asked.
    """
    started = time.monotonic()
    if not records:
        raise FitError("no valid trial logs to fit")
    laws = spec.laws()
    law_params = {law: params_for(law, spec.params) for law in laws}
    need = required_genomes(max(len(p) for p in law_params.values()))
    have = len(genome_groups(records))
    if have < need:
        k = max(len(p) for p in law_params.values())
        raise FitError(
            f"{have} gaits logged ({len(records)} trials): fitting {k} parameters needs at least {need} different gaits "
            f"(2 per parameter to fit, {MIN_HOLDOUT} held out)", "record more (hilgait twin record) or fit fewer --params",
        )
    train, test = split_by_genome(records, spec.holdout, spec.seed)
    notes: list[str] = []
    with Replayer(records, spec.workers) as rep:
        default = validate(rep, base, test, spec.weights, progress, "default twin")
        fits = []
        for law in laws:
            lf = fit_law(rep, base, law, law_params[law], train, spec, progress)
            lf.validation = validate(rep, lf.physics, test, spec.weights, progress, f"fitted {law} twin")
            fits.append(lf)
    best = min(fits, key=lambda f: f.validation["loss"])
    wall = time.monotonic() - started
    report = FitReport(best.physics, fits, default, repeatability(records), train, test, wall, notes)
    report.physics = best.physics.with_values(fit=provenance(report, best, records, sources, spec))
    return report


def _clean(x: Any) -> Any:
    """TOML-able: no None (left out), floats as floats."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if v is not None}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x if v is not None]
    if isinstance(x, (np.floating, float)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def provenance(report: FitReport, best: LawFit, records: Sequence[TrialRecord], sources: Sequence[str], spec: FitSpec) -> dict[str, Any]:
    """The [fit] table of twin.toml: which logs, the loss, the budget, the split, the numbers before and after."""

    def summary(v: dict[str, Any]) -> dict[str, Any]:
        return {k: v[k] for k in ("median_abs_speed_error_m_s", "median_rel_speed_error_fast", "fast_gaits", "spearman", "joint_rms_deg", "loss")}

    return _clean({
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "morphology": records[0].morphology,
        "logs": [str(s) for s in sources],
        "trials": len(records), "train_trials": len(report.train), "test_trials": len(report.test),
        "split": f"by genome: {spec.holdout:g} of the gaits (at least {MIN_HOLDOUT}) held out with all their walks, seed {spec.seed}",
        "loss": f"mean over trials of {spec.weights[0]:g} (rms_q / 2 deg)^2 + {spec.weights[1]:g} (rms_d / 1 cm)^2, "
        f"replaying the warm-up and {spec.periods} scored periods (validation: all)",
        "budget": {"evaluations_per_law": spec.evaluations, "periods": spec.periods, "workers": spec.workers, "wall_time_s": round(report.wall_time_s, 1)},
        "servo": best.servo,
        "params": {k: physics_value(best.physics, k) for k in best.params},
        "laws": {
            f.servo: {"train_loss_start": f.train_loss_start, "train_loss": f.train_loss, "evaluations": f.evaluations, "test_loss": f.validation["loss"]}
            for f in report.laws
        },
        "default": summary(report.default),
        "fitted": summary(best.validation),
        "repeatability": report.repeatability,
    })


def format_report(report: FitReport) -> str:
    """The fit's summary, as printed."""
    lines = [f"fit: {len(report.train)} training and {len(report.test)} held-out trials, {report.wall_time_s:.0f} s"]
    for f in report.laws:
        vals = ", ".join(f"{k} {physics_value(f.physics, k):.4g}" for k in f.params)
        lines.append(
            f"  {f.servo} law: training loss {f.train_loss_start:.3g} -> {f.train_loss:.3g} ({f.evaluations} evaluations), "
            f"held-out loss {f.validation['loss']:.3g}: {vals}"
        )
    if len(report.laws) > 1:
        best = min(report.laws, key=lambda f: f.validation["loss"])
        lines.append(f"  the {best.servo} law fits the held-out logs better")
    lines.append("  held-out gaits                       default twin   fitted twin")
    rows = (
        ("median |speed error| (m/s)", "median_abs_speed_error_m_s", "{:.3f}"),
        (f"median rel. error (> {FAST_GAIT} m/s)", "median_rel_speed_error_fast", "{:.1%}"),
        ("Spearman of speeds", "spearman", "{:.2f}"),
        ("joint tracking RMS (deg)", "joint_rms_deg", "{:.2f}"),
        ("loss", "loss", "{:.3g}"),
    )
    fitted = min(report.laws, key=lambda f: f.validation["loss"]).validation
    for label, key, fmt in rows:
        a, b = report.default.get(key, math.nan), fitted.get(key, math.nan)
        lines.append(f"  {label:<36} {_fmt(fmt, a):>12}   {_fmt(fmt, b):>11}")
    rep = report.repeatability
    if rep.get("rewalked_genomes"):
        lines.append(
            f"  the rig's own repeatability ({rep['rewalked_genomes']} gaits walked twice): Spearman {_fmt('{:.2f}', rep['spearman_walk1_walk2'])}, "
            f"median |walk 1 - walk 2| {rep['median_abs_diff_m_s']:.3f} m/s"
        )
    else:
        lines.append("  the rig's own repeatability: no gait walked twice")
    lines.extend(f"  note: {n}" for n in report.notes)
    return "\n".join(lines)


def _fmt(fmt: str, v: float) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)
