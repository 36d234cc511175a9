"""A session's report: fitness per generation, speed per trial, servo temperatures, the best gait.

``hilgait report DIR`` (and the end of every session) writes ``report.png``
(four panels) plus the exports (CSV, best.json) into the session folder and
returns the text summary it prints.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hilgait.gait.genome import decode, genes
from hilgait.morphology import morphology
from hilgait.trials.app.export import export_session
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.rewalk import rewalk_summary


def session_kind(journal: Journal) -> str:
    """What walked the session's trials: the twin, the virtual rig of a dry run, or the robot."""
    if journal.meta("dry_run") is not None:
        return "dry run (virtual rig)"
    return "on the robot" if journal.settings.robot == "dynamixel" else "on the twin"


def write_report(journal: Journal) -> tuple[Path | None, str]:
    """Draw report.png and return (its path, a short text summary); an empty session gets one line and no plot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    settings = journal.settings
    morph = morphology(settings.morphology)
    rows = journal.trial_rows()
    if not rows:
        return None, f"{journal.folder}: no trial yet ({settings.describe()}, {session_kind(journal)}): nothing to report"
    export_session(journal)
    checks = journal.checks()
    gens = journal.generations()
    best = journal.best()

    fig = Figure(figsize=(12, 8), dpi=90)
    FigureCanvasAgg(fig)
    (a, b), (c, d) = fig.subplots(2, 2)
    fig.suptitle(f"{journal.folder.name}: {settings.morphology}, {settings.optimizer}, pop {settings.pop}, {session_kind(journal)}")

    if gens:
        g = np.array([r["generation"] for r in gens]) + 1
        mean, std = np.array([r["mean"] for r in gens]), np.array([r["std"] for r in gens])
        a.fill_between(g, mean - std, mean + std, alpha=0.3)
        a.plot(g, mean, "o-", label="mean +/- std")
        a.plot(g, [r["best"] for r in gens], "--", label="best")
        a.legend()
    a.set(title="fitness per generation", xlabel="generation", ylabel="fitness (Eq. 2)")
    a.xaxis.set_major_locator(MaxNLocator(integer=True))

    ok = [r for r in rows if r["valid"] and not r["failed"]]
    bad = [r for r in rows if not r["valid"]]
    failed = [r for r in rows if r["failed"]]
    b.plot([r["id"] for r in ok], [r["speed"] for r in ok], ".", label="population")
    for kind, marker in (("reference", "s"), ("elite", "^"), ("rewalk", "*")):
        ks = [k for k in checks if k["kind"] == kind and k["valid"]]
        if ks:
            b.plot([k["after_trial"] for k in ks], [k["speed"] for k in ks], marker, label=f"{kind} gait")
    if bad:
        b.plot([r["id"] for r in bad], [0.0] * len(bad), "x", color="red", label="invalid (re-run)")
    b.set(title="speed per trial", xlabel="trial", ylabel="speed (m/s)")
    b.legend()

    temps = [(r["id"], r["extra"].get("peak_temperature_c", math.nan)) for r in rows]
    temps = [(i, t) for i, t in temps if t is not None and math.isfinite(t)]
    if temps:
        c.plot(*zip(*temps), ".-")
        c.axhline(70.0, color="red", lw=0.8, label="stop (70 C)")
        c.legend()
    else:
        c.text(0.5, 0.5, "no servo temperatures (the twin has none)" if settings.robot == "twin" else "no temperatures journaled", ha="center", va="center", transform=c.transAxes)
    c.set(title="hottest servo per trial", xlabel="trial", ylabel="peak temperature (C)")

    names = [x.name for x in genes(morph)]
    if best is not None:
        d.barh(range(len(names)), best["genome"])
        d.set_yticks(range(len(names)), names, fontsize=8)
        d.set_xlim(0, 1)
    d.set(title="best gait's genes", xlabel="gene value (0 = Table 1's low, 1 = high)")
    fig.tight_layout()
    path = journal.folder / "report.png"
    fig.savefig(path)

    valid, invalid = len(ok), len(bad)
    reasons: dict[str, int] = {}
    for r in bad:
        key = r["invalid"].value if r["invalid"] is not None else "?"
        reasons[key] = reasons.get(key, 0) + 1
    host = sum(1 for r in bad if r["invalid"] is not None and not r["invalid"].counts_as_attempt)
    lines = [f"{journal.folder}: {len(gens)}/{settings.gens} generations, {session_kind(journal)}, {valid} valid and {invalid} invalid trials"]
    if rows:
        rate = 100.0 * (invalid - host) / len(rows)
        lines.append(f"invalid-trial rate {rate:.1f} % (not counting {host} operator actions and host overruns)")
    if reasons:
        lines.append("invalid trials: " + ", ".join(f"{n} {k}" for k, n in sorted(reasons.items())))
    for r in failed:
        lines.append(f"failed genome: generation {r['generation']} slot {r['slot']}, {r['extra'].get('failed_attempts', '?')} failed attempts, scored as standing ({r['fitness']:.2f})")
    if best is not None:
        p = decode(best["genome"], morph)
        lines.append(f"best single trial: fitness {best['fitness']:.2f}, {best['distance']:.3f} m at {best['speed']:.3f} m/s (generation {best['generation']})")
        lines.append("      " + ", ".join(f"{g.name} {getattr(p, g.name) * (1000 if g.unit == 'mm' else (180 / math.pi if 'deg' in g.unit else 100)):.0f} {g.unit}" for g in genes(morph)))
    for k, c in enumerate(rewalk_summary(journal)):
        label = "best gait, re-walked" if k == 0 else "candidate, re-walked"
        lines.append(f"{label}: {c['speed_mean']:.3f} +/- {c['speed_std']:.3f} m/s, fitness {c['fitness_mean']:.2f} +/- {c['fitness_std']:.2f} ({c['walks']} walks)")
    refs = [k for k in checks if k["kind"] == "reference" and k["valid"]]
    if len(refs) >= 2:
        lines.append(f"reference gait: {refs[0]['speed']:.3f} m/s first, {refs[-1]['speed']:.3f} m/s last ({len(refs)} walks): drift {refs[-1]['speed'] - refs[0]['speed']:+.3f} m/s")
    lines.append(f"report: {path}")
    return path, "\n".join(lines)


def report(folder: Path) -> int:
    """``hilgait report DIR``: draw the report and print its summary."""
    with Journal.open(folder) as journal:
        _, text = write_report(journal)
    print(text)
    return 0
