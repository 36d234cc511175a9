"""Twin identification (docs/benchmarks.md): fit the twin to logged trials of perturbed "reality" rigs, then predict held-out gaits.

Each case: a reality rig (``examples/reality/*.toml``, docs/twin.md: the ax18
servo law with other constants, masses, friction, reading noise, per-trial
variation on) walks the default record design on the
fast reality path (``LoggedReality``: the virtual rig's physics without pty,
bus or wall clock): a Latin hypercube of ``gaits`` genomes at the default trial
settings (2 warm-up + 12 scored periods), then the ``rewalk`` fastest walked
once more (as ``hilgait twin record`` does). ``twin fit`` (default subset,
ax18 law) fits on the training gaits; the default twin and the fitted twin
predict the held-out gaits (30 %, split by genome).

    .venv/bin/python benchmarks/twin_fit.py                       # 3 rigs x 3 morphologies, 50 trials
    .venv/bin/python benchmarks/twin_fit.py --rigs soft --morphologies active --gaits 15 --rewalk 5   # 20 trials
    .venv/bin/python benchmarks/twin_fit.py --rigs soft --morphologies active --gaits 80 --rewalk 20  # 100 trials
    .venv/bin/python benchmarks/twin_fit.py --tradeoff            # one case: periods replayed x evaluations
    .venv/bin/python benchmarks/twin_fit.py --minutes 30          # stop starting cases after 30 minutes

Prints a Markdown table and writes benchmarks/results/twin_fit.json.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit, physics_value
from hilgait.sim_twin.physics import TwinPhysics, load_physics
from hilgait.trial.log import TrialRecord
from hilgait.trial.plan import TrialConfig

REALITY_FILES = Path(__file__).resolve().parents[1] / "examples" / "reality"
RIGS = ("soft", "stiff-laggy", "heavy")  # examples/reality/<name>.toml: documented in docs/twin.md ("Reality files")


def reality(name: str) -> TwinPhysics:
    return load_physics(REALITY_FILES / f"{name}.toml", "reality")


def record(rig: str, morph: str, gaits: int, rewalk: int, seed: int, config: TrialConfig, first_trial: int = 1) -> list[TrialRecord]:
    """The record design on the reality rig: ``gaits`` LHS genomes, then the ``rewalk`` fastest again (trials numbered from ``first_trial``)."""
    genomes = latin_hypercube(gaits, genome_length(morphology(morph)), np.random.default_rng(seed))
    walker = LoggedReality(morph, config, reality(rig), first_trial)
    try:
        logs = [walker.walk(g).log for g in genomes]
        fastest = np.argsort([-r.measured_speed for r in logs])[:rewalk]  # type: ignore[union-attr]
        logs += [walker.walk(genomes[i]).log for i in fastest]
    finally:
        walker.close()
    return logs  # type: ignore[return-value]


def case(rig: str, morph: str, args: argparse.Namespace, spec: FitSpec) -> dict:
    t = time.monotonic()
    logs = record(rig, morph, args.gaits, args.rewalk, args.seed, TrialConfig())
    walk_s = time.monotonic() - t
    report = fit(logs, [f"{rig}/{morph}/{i}" for i in range(len(logs))], spec)
    law = min(report.laws, key=lambda f: f.validation["loss"])
    return {
        "rig": rig, "morphology": morph, "trials": len(logs), "walk_s": walk_s, "fit_s": report.wall_time_s,
        "evaluations": law.evaluations, "periods": spec.periods, "servo": law.servo,
        "default": {k: v for k, v in report.default.items() if not isinstance(v, list)},
        "fitted": {k: v for k, v in law.validation.items() if not isinstance(v, list)},
        "repeatability": report.repeatability,
        "params": {k: physics_value(law.physics, k) for k in law.params},
        "truth": {k: physics_value(reality(rig), k) for k in law.params},
    }


def fmt(v: float, f: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f.format(v)


def row(r: dict) -> str:
    d, f, rep = r["default"], r["fitted"], r["repeatability"]
    return (
        f"| {r['rig']} | {r['morphology']} | {r['trials']} "
        f"| {fmt(d['median_abs_speed_error_m_s'], '{:.3f}')} / {fmt(f['median_abs_speed_error_m_s'], '{:.3f}')} "
        f"| {fmt(d['median_rel_speed_error_fast'], '{:.0%}')} / {fmt(f['median_rel_speed_error_fast'], '{:.0%}')} ({f['fast_gaits']}) "
        f"| {fmt(d['spearman'], '{:.2f}')} / {fmt(f['spearman'], '{:.2f}')} | {fmt(rep.get('spearman_walk1_walk2', math.nan), '{:.2f}')} "
        f"| {fmt(d['joint_rms_deg'], '{:.1f}')} / {fmt(f['joint_rms_deg'], '{:.1f}')} | {r['evaluations']} x {r['periods']} | {r['fit_s'] / 60:.1f} |"
    )


HEADER = (
    "| rig | morphology | trials | median abs speed error (m/s), default / fitted | median rel. error > 0.1 m/s (held-out fast gaits) "
    "| Spearman default / fitted | rig's own Spearman (walk 1 vs 2) | joint RMS (deg) | evaluations x periods | fit (min, 2 cores) |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rigs", default=",".join(RIGS))
    ap.add_argument("--morphologies", default="nofoot,static,active")
    ap.add_argument("--gaits", type=int, default=40)
    ap.add_argument("--rewalk", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--evaluations", type=int, default=FitSpec().evaluations)
    ap.add_argument("--periods", type=int, default=FitSpec().periods)
    ap.add_argument("--servo", default="ax18")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--minutes", type=float, default=math.inf, help="start no new case after this many minutes")
    ap.add_argument("--tradeoff", action="store_true", help="one case (the first rig and morphology) at several budgets")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "twin_fit.json")
    args = ap.parse_args()
    started = time.monotonic()
    results = []
    print(HEADER)
    if args.tradeoff:
        rig, morph = args.rigs.split(",")[0], args.morphologies.split(",")[0]
        for periods, evaluations in ((2, 120), (2, 240), (4, 120), (4, 240), (12, 120)):
            spec = FitSpec(servo=args.servo, evaluations=evaluations, periods=periods, workers=args.workers, seed=args.seed)
            results.append(case(rig, morph, args, spec))
            print(row(results[-1]), flush=True)
    else:
        spec = FitSpec(servo=args.servo, evaluations=args.evaluations, periods=args.periods, workers=args.workers, seed=args.seed)
        for rig in args.rigs.split(","):
            for morph in args.morphologies.split(","):
                if (time.monotonic() - started) / 60 > args.minutes:
                    print(f"(stopped starting cases after {args.minutes:g} minutes: {rig}/{morph} and later not run)")
                    break
                results.append(case(rig, morph, args, spec))
                print(row(results[-1]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, default=float) + "\n")
    print(f"total {(time.monotonic() - started) / 60:.1f} min; {args.out}")


if __name__ == "__main__":
    main()
