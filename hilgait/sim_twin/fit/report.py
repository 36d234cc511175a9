"""What a fit found and how it is told: held-out metrics, the rig's repeatability, twin.toml's [fit] provenance, the printed summary.

Validation on held-out gaits: the twin's speed over all scored periods when it
replays each held-out trial's goals, against the measured speed: median
absolute error (m/s), median relative error for gaits faster than
``FAST_GAIT``, Spearman rank correlation, joint-tracking RMS (deg); and the
rig's own repeatability from genomes walked more than once (Spearman of walk 1
vs walk 2). An ensemble's members are told apart on the same held-out gaits:
how much they disagree (the spread of their predicted speeds) and whether the
measured speed falls inside it (``ensemble_metrics``).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from hilgait.sim_twin.fit.logs import MIN_HOLDOUT, genome_groups
from hilgait.sim_twin.fit.replay import scored_periods
from hilgait.sim_twin.fit.spec import FitSpec, physics_value
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.log import TrialRecord

FAST_GAIT = 0.1  # m/s: relative errors only for gaits faster than this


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


def ensemble_metrics(predicted: np.ndarray, measured: np.ndarray) -> dict[str, Any]:
    """The members' (K, n) predicted speeds on n held-out trials against the measured: their spread (std, max - min), how often
    the measured speed falls inside [min, max], and the members' mean's errors and Spearman."""
    lo, hi = predicted.min(axis=0), predicted.max(axis=0)
    mean = predicted.mean(axis=0)
    return {
        "members": int(predicted.shape[0]),
        "median_spread_std_m_s": float(np.median(predicted.std(axis=0))),
        "median_range_m_s": float(np.median(hi - lo)),
        "inside_range": float(np.mean((measured >= lo) & (measured <= hi))),
        "mean_median_abs_speed_error_m_s": float(np.median(np.abs(mean - measured))),
        "mean_spearman": _spearman(mean, measured),
        "member_spearman": [_spearman(p, measured) for p in predicted],
    }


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


@dataclass
class LawFit:
    """One servo law's fit: the constants fitted, the physics found, its training losses and its held-out validation."""

    servo: str
    params: tuple[str, ...]
    physics: TwinPhysics
    train_loss_start: float
    train_loss: float
    evaluations: int
    validation: dict[str, Any] = field(default_factory=dict)
    candidates: list[TwinPhysics] = field(default_factory=list, repr=False)  # every candidate the search walked
    per_trial: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)  # their training losses, per trial


@dataclass
class FitReport:
    """A fit's outcome: the twin it keeps, every law's fit, the starting twin's validation, the split and the notes."""

    physics: TwinPhysics  # the better law's fitted physics, its [fit] provenance filled
    laws: list[LawFit]
    default: dict[str, Any]  # validation of the base twin (the default one, or --from's): where the fit started
    repeatability: dict[str, float]
    train: list[int]
    test: list[int]
    wall_time_s: float
    notes: list[str]
    periods: list[int] = field(default_factory=list)  # the scored periods the training replays covered (each value once, ascending)
    ensemble: dict[str, Any] = field(default_factory=dict)  # the members' disagreement on the held-out gaits ({}: no ensemble)
    start: str = "default twin"  # what the fit started from: "default twin", or "base twin" (--from, or a staged fit's earlier stage)
    bench: bool = False  # the held-out logs are servo bench logs: the hub was locked, so no speeds to compare

    def best(self) -> LawFit:
        """The law kept: the lower held-out loss."""
        return min(self.laws, key=lambda f: f.validation["loss"])

    def held_out_losses(self) -> tuple[float, float]:
        """(the kept fit's held-out loss, the starting twin's): a fit is worse than its start when the first is larger."""
        return self.best().validation["loss"], self.default["loss"]


def replayed_periods(records: Sequence[TrialRecord], train: Sequence[int], periods: int) -> list[int]:
    """The scored periods the training replays cover: ``periods``, or fewer where a log holds fewer (each value once, ascending)."""
    return sorted({scored_periods(records[i], periods) for i in train})


def periods_text(periods: Sequence[int]) -> str:
    """'2', or '2-4' when the logs differ."""
    return str(periods[0]) if len(periods) == 1 else f"{periods[0]}-{periods[-1]}"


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
        f"replaying the warm-up and {periods_text(report.periods)} scored periods (validation: all)",
        "budget": {
            "evaluations_per_law": spec.evaluations, "periods": report.periods[-1], "workers": spec.workers, "wall_time_s": round(report.wall_time_s, 1),
        },
        "servo": best.servo,
        "params": {k: physics_value(best.physics, k) for k in best.params},
        "laws": {
            f.servo: {"train_loss_start": f.train_loss_start, "train_loss": f.train_loss, "evaluations": f.evaluations, "test_loss": f.validation["loss"]}
            for f in report.laws
        },
        "default": summary(report.default),
        "fitted": summary(best.validation),
        "repeatability": report.repeatability,
        "ensemble": {
            **report.ensemble, "how": "bootstrap over the training gaits on the search's candidates; member 1 is the fit"
            + ("; then widened on the held-out gaits (calibration)" if "calibration" in report.ensemble else ""),
        } if report.ensemble else None,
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
        lines.append(f"  the {report.best().servo} law fits the held-out logs better")
    lines.append(f"  {'held-out bench trials' if report.bench else 'held-out gaits':<36} {report.start:>12}   fitted twin")
    speeds = (
        ("median |speed error| (m/s)", "median_abs_speed_error_m_s", "{:.3f}"),
        (f"median rel. error (> {FAST_GAIT} m/s)", "median_rel_speed_error_fast", "{:.1%}"),
        ("Spearman of speeds", "spearman", "{:.2f}"),
    )
    rows = (*(() if report.bench else speeds), ("joint tracking RMS (deg)", "joint_rms_deg", "{:.2f}"), ("loss", "loss", "{:.3g}"))
    fitted = report.best().validation
    for label, key, fmt in rows:
        a, b = report.default.get(key, math.nan), fitted.get(key, math.nan)
        lines.append(f"  {label:<36} {_fmt(fmt, a):>12}   {_fmt(fmt, b):>11}")
    rep = report.repeatability
    if report.bench:
        pass  # a bench log walks no gait: no speeds, no repeatability
    elif rep.get("rewalked_genomes"):
        lines.append(
            f"  the rig's own repeatability ({rep['rewalked_genomes']} gaits walked twice): Spearman {_fmt('{:.2f}', rep['spearman_walk1_walk2'])}, "
            f"median |walk 1 - walk 2| {rep['median_abs_diff_m_s']:.3f} m/s"
        )
    else:
        lines.append("  the rig's own repeatability: no gait walked twice")
    e = report.ensemble
    if e and not report.bench:
        lines.append(
            f"  ensemble of {e['members']} (a bootstrap over the gaits): on the held-out gaits the members' speeds differ by "
            f"{e['median_range_m_s']:.3f} m/s (median max - min; std {e['median_spread_std_m_s']:.3f}); the measured speed is inside "
            f"their range for {e['inside_range']:.0%}; their mean: Spearman {_fmt('{:.2f}', e['mean_spearman'])}, "
            f"median |error| {e['mean_median_abs_speed_error_m_s']:.3f} m/s"
        )
        c = e.get("calibration")
        if c:
            lines.append(
                f"  --calibrate: the members' offsets from the fit widened x{c['scale']:g}: inside their range {c['inside_range_before']:.0%} -> "
                f"{e['inside_range']:.0%} of the held-out gaits (target {c['target_inside_range']:.0%}"
                f"{'' if c['reached'] else ', not reached by x' + format(c['scales_tried'][-1], 'g')}; fitted on these gaits, so not a check of it)"
            )
    lines.extend(f"  note: {n}" for n in report.notes)
    return "\n".join(lines)


def _fmt(fmt: str, v: float) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)
