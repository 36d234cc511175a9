"""The search: CMA-ES over the chosen constants of each servo law, minimizing the mean training loss; then validation.

The search is the project's own ``CMAES`` optimizer (``hilgait.optimizer.cmaes``:
pycma, bounded to the [0, 1] box, seeded through its ``randn``, quiet), told
minus the loss. Budget: ``evaluations`` candidate twins per law, each replaying
every training trial once; the start (the base physics) is the first, and a
last generation cut short by the budget is walked but not told. Each law's
fitted twin and the base twin are then validated on the held-out gaits; the law
whose fit has the lower held-out loss is kept.

The ensemble (``FitSpec.ensemble`` = K >= 2 members; 0: one twin): a bootstrap
over the training gaits, on the candidates the search already walked. Member 1
is the fit itself; each other member is the candidate with the lowest training
loss on a resample (with replacement, by genome, all of a gait's walks
together) of the training gaits, never one chosen before. It costs no replay
beyond the members' held-out validation: the search's per-trial losses are
kept. (The CMA-ES final distribution was the other candidate: it measures the
search's step size, which shrinks to nothing as it converges, not what the logs
leave open.) ``FitSpec.calibrate`` then widens the members until the held-out speeds fall inside their range at the
nominal rate (``spread.calibrate``): a bootstrap's spread is the logs' sampling error, not the model class's.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from hilgait.optimizer.cmaes import CMAES
from hilgait.sim_twin.fit.logs import MIN_HOLDOUT, genome_groups, required_genomes, split_by_genome
from hilgait.sim_twin.fit.replay import Replayer, is_bench_log, speed_of, trial_loss
from hilgait.sim_twin.fit.report import FitReport, LawFit, ensemble_metrics, metrics, periods_text, provenance, repeatability, replayed_periods
from hilgait.sim_twin.fit.spec import FitError, FitSpec, candidate, params_for, physics_value, to_unit
from hilgait.sim_twin.fit.spread import calibrate
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.log import TrialRecord


class Progress(Protocol):
    """What a fit reports as it goes: a stage of ``total`` replays, then each replay done."""

    def start(self, what: str, total: int) -> None: ...

    def advance(self, n: int = 1) -> None: ...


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


def fit_law(
    replayer: Replayer, base: TwinPhysics, servo: str, params: tuple[str, ...], train: Sequence[int], spec: FitSpec, progress: Progress | None = None,
) -> LawFit:
    """CMA-ES over ``params`` of the ``servo`` law: minimize the mean training loss within ``spec.evaluations`` candidates."""
    start = base.with_values(servo=servo)
    x0 = np.array([to_unit(k, physics_value(start, k)) for k in params])

    walked: list[np.ndarray] = []  # every candidate walked, and its per-training-trial losses (the ensemble's bootstrap)
    per_trial: list[np.ndarray] = []

    def losses(xs: Sequence[np.ndarray]) -> list[float]:
        tasks = [(candidate(start, params, x), i, spec.periods) for x in xs for i in train]
        reps = replayer.run(tasks, None if progress is None else progress.advance)
        per = np.array([trial_loss(r, spec.weights) for r in reps]).reshape(len(xs), len(train))
        walked.extend(np.asarray(x, dtype=float) for x in xs)
        per_trial.extend(per)
        return per.mean(axis=1).tolist()

    if progress is not None:
        progress.start(f"fitting the {servo} law ({len(params)} parameters, {spec.evaluations} twins x {len(train)} trials)", spec.evaluations * len(train))
    first = losses([x0])[0]
    best_x, best_f, used = x0, first, 1
    # at most a generation per evaluation: the evaluation budget, not the generations, ends the search
    es = CMAES(len(params), np.random.default_rng(spec.seed), spec.popsize or None, spec.evaluations, spec.sigma0, x0)
    while used < spec.evaluations and not es.stop():
        batch = es.ask()
        xs = list(batch[: spec.evaluations - used])
        fs = losses(xs)
        used += len(xs)
        if len(xs) == es.pop:
            es.tell(batch, -np.array(fs))  # the optimizer maximizes: minus the loss
        k = int(np.argmin(fs))
        if fs[k] < best_f:
            best_x, best_f = xs[k], fs[k]
    lf = LawFit(servo, params, candidate(start, params, best_x), first, best_f, used)
    lf.candidates = [candidate(start, params, x) for x in walked]
    lf.per_trial = np.array(per_trial)
    return lf


def bootstrap_members(per_trial: np.ndarray, groups: Sequence[Sequence[int]], k: int, seed: int) -> list[int]:
    """Indices of ``k`` distinct candidates (rows of ``per_trial``, (candidates, training trials)): the best on all the
    trials, then the best on each of ``k - 1`` resamples of the gaits (``groups``: columns of one gait), seeded."""
    mean = np.nanmean(per_trial, axis=1)
    chosen = [int(np.nanargmin(mean))]
    rng = np.random.default_rng([seed, 0xB007])
    while len(chosen) < min(k, len(per_trial)):
        w = np.zeros(per_trial.shape[1])
        for g in rng.integers(0, len(groups), len(groups)):
            w[list(groups[g])] += 1.0
        loss = np.nan_to_num(per_trial, nan=np.inf) @ w / w.sum()
        loss[chosen] = np.inf
        chosen.append(int(np.argmin(loss)))
    return chosen


def fit_ensemble(
    replayer: Replayer, lf: LawFit, records: Sequence[TrialRecord], train: Sequence[int], test: Sequence[int], spec: FitSpec,
    progress: Progress | None = None,
) -> tuple[list[TwinPhysics], dict[str, Any]]:
    """The ensemble's members (the fit first) and their disagreement on the held-out gaits (``ensemble_metrics``)."""
    col = {i: c for c, i in enumerate(train)}
    groups = [[col[i] for i in g if i in col] for g in genome_groups(records)]
    picks = bootstrap_members(lf.per_trial, [g for g in groups if g], spec.members, spec.seed)
    if len(picks) < spec.members:
        raise FitError(
            f"--ensemble {spec.members}: the search walked only {len(lf.candidates)} candidate twins",
            f"give --evaluations of at least {spec.members}, or a smaller --ensemble",
        )
    members = [lf.physics] + [lf.candidates[i] for i in picks[1:]]

    def predict(twins: Sequence[TwinPhysics], what: str = "ensemble member") -> np.ndarray:
        return np.array([validate(replayer, m, test, spec.weights, progress, f"{what} {k}")["predicted_m_s"] for k, m in enumerate(twins, 2)])

    measured = np.array(lf.validation["measured_m_s"])
    predicted = np.vstack([lf.validation["predicted_m_s"], predict(members[1:])])
    if not spec.calibrate:
        return members, ensemble_metrics(predicted, measured)
    members, predicted, record = calibrate(members, lf.params, predicted, measured, lambda twins: predict(twins, "widened member"))
    return members, {**ensemble_metrics(predicted, measured), "calibration": record}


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
    periods = replayed_periods(records, train, spec.periods)
    notes: list[str] = []
    if periods[-1] < spec.periods:
        notes.append(f"--periods {spec.periods}: the training logs hold {periods_text(periods)} scored periods, so {periods_text(periods)} were replayed")
    with Replayer(records, spec.workers) as rep:
        default = validate(rep, base, test, spec.weights, progress, "default twin")
        fits = []
        for law in laws:
            lf = fit_law(rep, base, law, law_params[law], train, spec, progress)
            lf.validation = validate(rep, lf.physics, test, spec.weights, progress, f"fitted {law} twin")
            fits.append(lf)
        best = min(fits, key=lambda f: f.validation["loss"])
        members, spread = fit_ensemble(rep, best, records, train, test, spec, progress) if spec.members >= 2 else ([], {})
    wall = time.monotonic() - started
    start = "default twin" if base == TwinPhysics() else "base twin"
    bench = all(is_bench_log(records[i]) for i in test)
    report = FitReport(fits[0].physics, fits, default, repeatability(records), train, test, wall, notes, periods, spread, start, bench)
    report.physics = best.physics.with_values(fit=provenance(report, best, records, sources, spec))
    if members:
        report.physics = report.physics.with_values(ensemble=tuple(m.with_values(fit={"member": k}) for k, m in enumerate(members, 1)))
    return report
