"""compare.md: the comparison's tables as Markdown a paper can cite, read from the same rows as the CSV files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hilgait.trials.app.compare.comparison import Comparison, trial_noise
from hilgait.trials.app.compare.sessions import short_name
from hilgait.trials.app.compare.stats import ALPHA, BOOTSTRAP_SEED, DELTA_SPEED, N_RESAMPLES, POWER, mean_std, rewalks_for_difference, walks_needed, z_power
from hilgait.trials.app.compare.tables import GROUP_STAT, Row, Tables, quantities, unfinished
from hilgait.trials.session.settings import SessionSettings

PAPER_TABLE4 = {"active": (3.46, 40.86, 0.08), "static": (6.91, 28.04, 0.24), "nofoot": (3.46, 117.63, 0.03)}  # m, s, m/s


def _pm(m: float, s: float, digits: int) -> str:
    """'m +/- s', 'm' without a std, '-' without a mean."""
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f}" if math.isnan(s) else f"{m:.{digits}f} +/- {s:.{digits}f}"


def _pm_of(x: np.ndarray, digits: int) -> str:
    return _pm(*mean_std(x), digits)


def _n(n: int, unit: str) -> str:
    """'1 walk', '3 walks', '1 session'."""
    return f"{n} {unit[:-1] if n == 1 and unit.endswith('s') else unit}"


def _duration(seconds: float) -> str:
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.0f} s"


def _time_spent(r: Row) -> str:
    rig, sim = r["rig_time_s"], r["simulated_time_s"]
    parts = ([f"{_duration(rig)} rig"] if rig else []) + ([f"{_duration(sim)} simulated"] if sim else [])
    return " + ".join(parts) or "0 s"


def _ci_text(low: float | None, high: float | None, digits: int = 3) -> str:
    return "n/a (fewer than 2 values)" if low is None or high is None else f"[{low:.{digits}f}, {high:.{digits}f}]"


def _trial_text(s: SessionSettings) -> str:
    return f"{s.warmup_periods} warm-up + {s.periods} scored periods of {s.gait_period:g} s (duty {s.duty:g}), {s.tick_hz:g} Hz ticks"


def _columns(*names: str) -> list[str]:
    """A Markdown table's header and rule."""
    return ["| " + " | ".join(names) + " |", "|---" * len(names) + "|"]


def _sessions(c: Comparison, t: Tables) -> list[str]:
    lines = ["## Sessions", "", *_columns("group", "session", "walked on", "optimizer", "seed", "generations", "best gait's walks", "speed (m/s)")]
    for r in t.sessions:
        done = f"{r['generations_done']}/{r['generations']}" + ("" if r["generations_done"] >= r["generations"] else " (unfinished)")
        walked = f"{_n(r['walks'], 'walks')} ({r['best_source']})"
        lines.append(
            f"| {r['group']} | {short_name(Path(r['session']))} | {r['kind']} | {r['optimizer']} | {r['seed']} | {done} | {walked} | "
            f"{_pm(r['speed_mean_m_s'], r['speed_std_m_s'], 3)} |"
        )
    notes = sorted({f"{s.best.source}: {s.best.note}" for g in c.groups for s in g.sessions if s.best.note})
    lines += [""] + [f"- {n}" for n in notes] + ([""] if notes else [])
    if c.mixed:
        per_group = (f"{g.name}: " + ", ".join(sorted({_trial_text(s.settings) for s in g.sessions})) for g in c.groups)
        return [*lines, "Trials (they differ): " + "; ".join(per_group) + ".", ""]
    return [*lines, f"Trials: {_trial_text(c.groups[0].sessions[0].settings)}.", ""]


def _table4(c: Comparison, t: Tables) -> list[str]:
    lines = [
        "## Table 4: the re-walked best gait",
        "",
        *_columns("group", "sessions", "over", "distance (m)", "time (s)", "speed (m/s)", "trials (valid / invalid / checks)", "time spent"),
    ]
    for r in t.table4:
        lines.append(
            f"| {r['group']} | {r['sessions']} | {_n(r['n'], r['over'])} | {_pm(r['distance_mean_m'], r['distance_std_m'], 3)} | "
            f"{_pm(r['time_mean_s'], r['time_std_s'], 1)} | {_pm(r['speed_mean_m_s'], r['speed_std_m_s'], 3)} | "
            f"{r['trials_valid']} / {r['trials_invalid']} / {r['checks']} | {_time_spent(r)} |"
        )
    if c.by == "morphology":
        for g in c.groups:
            if g.name in PAPER_TABLE4:
                d, tm, v = PAPER_TABLE4[g.name]
                lines.append(f"| paper: {g.name} | | 1 walk | {d:.2f} | {tm:.2f} | {v:.2f} | | |")
    lines += [
        "",
        "Mean +/- sample std (ddof 1). A walk's time is its scored part (scored periods x gait period; the paper timed a fixed distance). "
        "Over sessions: each session by the mean of its best gait's walks.",
    ]
    late = [u for g in c.groups for u in unfinished(g)]
    if late:
        lines += ["", "Unfinished sessions, compared on what they have: " + ", ".join(late) + "."]
    return lines


def _table3(c: Comparison, t: Tables) -> list[str]:
    labels = ", ".join(sorted({s.population_label for g in c.groups for s in g.sessions}))
    lines = [
        "## Table 3: final population and re-walked bests",
        "",
        f"Mean and std (ddof 0) over the pooled final populations of each group's sessions ({labels}), and over the re-walked bests ({c.unit}).",
        "",
        "| | " + " | ".join(f"{g.name} population | {g.name} re-walked best" for g in c.groups) + " |",
        "|---" * (2 * len(c.groups) + 1) + "|",
    ]
    rows = {(r["group"], r["quantity"]): r for r in t.table3}

    def cells(r: Row | None) -> str:
        if r is None:
            return "- | -"
        parts = ((r[f"{k}_mean"], r[f"{k}_std"], r[f"{k}_n"]) for k in ("population", "best"))
        return " | ".join(f"{m:.2f}" if n < 2 else f"{m:.2f} +/- {s:.2f}" for m, s, n in parts)

    for q in quantities():
        have = [rows.get((g.name, q)) for g in c.groups]
        if any(have):
            lines.append(f"| {q} | " + " | ".join(cells(r) for r in have) + " |")
    return lines


def power_text(c: Comparison) -> str:
    """The trial noise the sessions measured and the re-walks per group it asks for (or, unmeasured, examples)."""
    noise = trial_noise(c)
    z = z_power()
    if noise is None:
        why = "the twin is deterministic" if all(s.deterministic for g in c.groups for s in g.sessions) else "no session walked its best gait twice"
        examples = ", ".join(f"{rewalks_for_difference(s)} at sigma {s} m/s" for s in (0.01, 0.02, 0.05))
        return (
            f"Trial noise: not measured ({why}). Re-walks per group for a difference of {DELTA_SPEED} m/s (alpha {ALPHA}, power {POWER}): "
            f"n = 2 x {z:.3f}^2 x sigma^2 / {DELTA_SPEED}^2, e.g. {examples}."
        )
    sigma, dof, k = noise
    return (
        f"Trial noise: sigma = {sigma:.4f} m/s (pooled std of re-walks of one gait, {dof} degrees of freedom from {k} sessions). "
        f"To detect a difference of {DELTA_SPEED} m/s at alpha {ALPHA} and power {POWER}: n = 2 x {z:.3f}^2 x {sigma:.4f}^2 / {DELTA_SPEED}^2 "
        f"= {rewalks_for_difference(sigma)} re-walks per group (normal approximation; the rank test also needs at least {walks_needed()} per group)."
    )


def _statistics(c: Comparison, t: Tables) -> list[str]:
    lines = [
        "## Statistics of the best speed",
        "",
        f"Unit compared: {c.unit_text}.",
        "",
        *_columns("group", "n", "mean best speed (m/s)", "bootstrap 95 % CI"),
    ]
    groups = [r for r in t.stats if r["what"] == GROUP_STAT]
    pairs = [r for r in t.stats if r["what"] != GROUP_STAT]
    lines += [f"| {r['group_a']} | {_n(r['n_a'], c.unit)} | {r['estimate_m_s']:.3f} | {_ci_text(r['ci_low_m_s'], r['ci_high_m_s'])} |" for r in groups]
    if pairs:
        lines += ["", *_columns("difference", "n", "mean difference (m/s)", "bootstrap 95 % CI", "Mann-Whitney U (two-sided)")]
        lines += [
            f"| {p['group_a']} - {p['group_b']} | {p['n_a']} vs {p['n_b']} {c.unit} | {p['estimate_m_s']:+.3f} | "
            f"{_ci_text(p['ci_low_m_s'], p['ci_high_m_s'])} | {p['verdict']} |"
            for p in pairs
        ]
    return [
        *lines,
        "",
        f"Bootstrap: scipy's percentile bootstrap of the mean, {N_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}; with few values its interval is too narrow, "
        f"read it beside the rank test. A rank test of n1 against n2 values cannot give p below 2 / C(n1 + n2, n1).",
        "",
        power_text(c),
    ]


def _predictions(c: Comparison) -> list[str]:
    pred = [(g, np.vstack([s.predictions for s in g.sessions])) for g in c.groups]
    lines = ["## Twin predictions against measurements", ""]
    if not any(len(p) for _, p in pred):
        return [*lines, "No trial of these sessions carries a twin prediction (extra predicted_speed)."]
    lines += _columns(
        "group", "trials with a prediction", "predicted speed (m/s)", "measured speed (m/s)", "measured - predicted (m/s)",
        "best gait: predicted / re-walked (m/s)",
    )
    for g, p in pred:
        bests = [(s.best.predicted_speed, float(np.mean(s.best.speed))) for s in g.sessions if s.best.predicted_speed is not None]
        best_txt = ", ".join(f"{a:.3f} / {b:.3f}" for a, b in bests) or "-"
        if len(p):
            lines.append(f"| {g.name} | {len(p)} | {_pm_of(p[:, 0], 3)} | {_pm_of(p[:, 1], 3)} | {_pm_of(p[:, 1] - p[:, 0], 3)} | {best_txt} |")
        else:
            lines.append(f"| {g.name} | 0 | - | - | - | {best_txt} |")
    return lines


def markdown(c: Comparison, t: Tables, files: dict[str, Path]) -> str:
    """compare.md: sessions, Table 4, Table 3, the statistics, the twin's predictions, and the files beside it."""
    lines = [f"# Comparison by {c.by}: {', '.join(g.name for g in c.groups)}", ""]
    if c.mixed:
        lines += [
            f"**Mixed settings** ({', '.join(c.mixed)} differ; compared with --allow-mixed): a difference between the groups is not only"
            f" their {c.by}'s.", "",
        ]
    lines += _sessions(c, t) + _table4(c, t) + [""] + _table3(c, t) + [""] + _statistics(c, t) + [""] + _predictions(c)
    lines += ["", "## Files", ""] + [f"- {k}: {v.name}" for k, v in files.items()]
    if "best_so_far.png" in files:
        lines += ["", "![best speed so far](best_so_far.png)", "", "![re-walk spread](rewalk_spread.png)"]
    return "\n".join(lines) + "\n"
