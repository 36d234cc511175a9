"""Fidelity on the outside rig (docs/benchmarks.md, "The outside rig (MuJoCo)"; issue 19's "before" table).

The rig is outside the twin's model class (``examples/reality/outside*.toml``,
MuJoCo, docs/twin.md "The outside rig"). Per rig and morphology, as a user
would:

1. **Record**: the ``twin record`` design walked on the rig's fast path
   (``LoggedReality`` on the outside physics: MuJoCo without bus or wall clock),
   a seeded Latin hypercube of ``--gaits`` genomes at the default trial
   settings (2 warm-up + 12 scored periods), then the ``--rewalk`` fastest once
   more: 40 + 10 = **50 logged trials**.
2. **Fit**: ``twin fit`` with its defaults (``FitSpec()``: the ax18 law's five
   constants, body mass, ground friction, hub friction; 120 evaluations x 4
   periods; 30 % of the gaits held out), in process on the logs (what
   ``hilgait twin fit DIR`` does after loading them).
3. **Unseen gaits**: ``--unseen`` uniform random genomes (their own seed), each
   walked ``--walks`` times on the rig (walk-major, every walk its own trial
   number, so its own draw of floor, hub, battery and heat), and predicted by
   the default twin and the fitted twin (one walk each: the twins have no
   variation).

Printed and written to --out: Spearman of each twin's predicted speed against
the rig's mean speed, the median absolute speed error, the median relative
error for gaits whose rig mean is above 0.1 m/s, ``twin fit``'s own held-out
Spearman and relative error, the rig against itself (Spearman of walk 1 vs
walk 2 of the unseen gaits) and the fitted constants.

    nice .venv/bin/python benchmarks/transfer.py --rigs outside --morphologies active
    nice .venv/bin/python benchmarks/transfer.py --rigs outside,outside-worn --morphologies active,static
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer.bo import latin_hypercube
from hilgait.sim_twin.evaluate import RealityEvaluator, TwinEvaluator
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit, physics_value
from hilgait.sim_twin.outside.spec import OutsidePhysics, load_outside
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trials.trial.log import TrialRecord
from hilgait.trials.trial.plan import TrialConfig

REALITY_FILES = Path(__file__).resolve().parents[1] / "examples" / "reality"
UNSEEN_FIRST_TRIAL = 100_001  # the unseen gaits' rig walks: trial numbers of their own, after the recording's


def outside(name: str) -> OutsidePhysics:
    return load_outside(REALITY_FILES / f"{name}.toml")


def record(rig: OutsidePhysics, morph: str, gaits: int, rewalk: int, seed: int) -> list[TrialRecord]:
    """The ``twin record`` design on the rig: ``gaits`` LHS genomes, then the ``rewalk`` fastest again (trials 1, 2, ...)."""
    genomes = latin_hypercube(gaits, genome_length(morphology(morph)), np.random.default_rng(seed))
    walker = LoggedReality(morph, TrialConfig(), rig, 1)  # type: ignore[arg-type]  # the fast reality path takes either kind
    try:
        logs = [walker.walk(g).log for g in genomes]
        fastest = np.argsort([-r.measured_speed for r in logs])[:rewalk]  # type: ignore[union-attr]
        logs += [walker.walk(genomes[i]).log for i in fastest]
    finally:
        walker.close()
    return logs  # type: ignore[return-value]


def speeds(evaluator: TwinEvaluator, genomes: np.ndarray) -> np.ndarray:
    try:
        return np.array([evaluator(g).speed for g in genomes])
    finally:
        evaluator.close()


def compare(predicted: np.ndarray, measured: np.ndarray) -> dict:
    fast = measured > 0.1
    rel = np.abs(predicted[fast] - measured[fast]) / measured[fast]
    return {
        "spearman": float(spearmanr(predicted, measured).statistic),
        "median_abs_speed_error_m_s": float(np.median(np.abs(predicted - measured))),
        "median_rel_speed_error_fast": float(np.median(rel)) if fast.any() else math.nan,
        "fast_gaits": int(fast.sum()),
    }


def case(rig_name: str, morph: str, args: argparse.Namespace) -> dict:
    rig = outside(rig_name)
    t = time.monotonic()
    logs = record(rig, morph, args.gaits, args.rewalk, args.seed)
    record_s = time.monotonic() - t
    budget = {} if args.evaluations is None else {"evaluations": args.evaluations}
    spec = FitSpec(workers=args.workers, seed=args.seed, **budget)
    report = fit(logs, [f"{rig_name}/{morph}/{i}" for i in range(len(logs))], spec)
    law = min(report.laws, key=lambda f: f.validation["loss"])
    t = time.monotonic()
    genomes = np.random.default_rng(args.seed + 1000).uniform(size=(args.unseen, genome_length(morphology(morph))))
    walker = RealityEvaluator(morph, TrialConfig(), rig, UNSEEN_FIRST_TRIAL)
    try:
        walks = np.array([[walker(g).speed for g in genomes] for _ in range(args.walks)])
    finally:
        walker.close()
    unseen_s = time.monotonic() - t
    measured = walks.mean(axis=0)
    default = speeds(TwinEvaluator(morph, TrialConfig(), physics=TwinPhysics()), genomes)
    fitted = speeds(TwinEvaluator(morph, TrialConfig(), physics=report.physics), genomes)
    keep = ("spearman", "median_abs_speed_error_m_s", "median_rel_speed_error_fast", "fast_gaits", "joint_rms_deg", "loss")
    return {
        "rig": rig_name, "morphology": morph, "trials": len(logs), "unseen": args.unseen, "walks": args.walks,
        "record_s": record_s, "fit_s": report.wall_time_s, "unseen_s": unseen_s, "evaluations": law.evaluations, "periods": spec.periods,
        "unseen_default": compare(default, measured), "unseen_fitted": compare(fitted, measured),
        "rig_walk1_vs_walk2": float(spearmanr(walks[0], walks[1]).statistic),
        "rig_walk_median_abs_diff_m_s": float(np.median(np.abs(walks[0] - walks[1]))),
        "fit_heldout_default": {k: report.default.get(k) for k in keep}, "fit_heldout_fitted": {k: law.validation.get(k) for k in keep},
        "fit_repeatability": report.repeatability,
        "fitted": {k: physics_value(law.physics, k) for k in law.params},
        "speeds": {"rig_walks": walks.tolist(), "default": default.tolist(), "fitted": fitted.tolist()},
    }


def fmt(v: float | None, f: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f.format(v)


def rows(r: dict) -> list[str]:
    d, f = r["unseen_default"], r["unseen_fitted"]
    hd, hf = r["fit_heldout_default"], r["fit_heldout_fitted"]
    name = f"{r['rig']} / {r['morphology']}"
    return [
        f"| {name}: Spearman on the {r['unseen']} unseen gaits | {fmt(d['spearman'], '{:.2f}')} | {fmt(f['spearman'], '{:.2f}')} "
        f"| {fmt(r['rig_walk1_vs_walk2'], '{:.2f}')} |",
        f"| {name}: median abs. speed error | {fmt(d['median_abs_speed_error_m_s'], '{:.3f} m/s')} | {fmt(f['median_abs_speed_error_m_s'], '{:.3f} m/s')} "
        f"| {fmt(r['rig_walk_median_abs_diff_m_s'], '{:.3f} m/s')} |",
        f"| {name}: median rel. error, gaits > 0.1 m/s ({d['fast_gaits']}) | {fmt(d['median_rel_speed_error_fast'], '{:.0%}')} "
        f"| {fmt(f['median_rel_speed_error_fast'], '{:.0%}')} | |",
        f"| {name}: `twin fit`'s own held-out report: Spearman / rel. error "
        f"| {fmt(hd['spearman'], '{:.2f}')} / {fmt(hd['median_rel_speed_error_fast'], '{:.0%}')} "
        f"| {fmt(hf['spearman'], '{:.2f}')} / {fmt(hf['median_rel_speed_error_fast'], '{:.0%}')} | |",
    ]


HEADER = "| case | default twin | fitted twin | the rig against itself (walk 1 vs 2) |\n|---|---|---|---|"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rigs", default="outside")
    ap.add_argument("--morphologies", default="active,static")
    ap.add_argument("--gaits", type=int, default=40)
    ap.add_argument("--rewalk", type=int, default=10)
    ap.add_argument("--unseen", type=int, default=30)
    ap.add_argument("--walks", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--evaluations", type=int, default=None, help="default: twin fit's")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "transfer.json")
    args = ap.parse_args()
    started = time.monotonic()
    results = json.loads(args.out.read_text()) if args.out.exists() else []
    print(HEADER)
    for rig in args.rigs.split(","):
        for morph in args.morphologies.split(","):
            r = case(rig, morph, args)
            results = [x for x in results if (x["rig"], x["morphology"]) != (rig, morph)] + [r]
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(results, indent=1, default=float) + "\n")
            print("\n".join(rows(r)), flush=True)
            print(f"  (record {r['record_s'] / 60:.1f} min, fit {r['fit_s'] / 60:.1f} min, unseen walks {r['unseen_s'] / 60:.1f} min; fitted: "
                  + ", ".join(f"{k} {v:.4g}" for k, v in r["fitted"].items()) + ")", flush=True)
    print(f"total {(time.monotonic() - started) / 60:.1f} min; {args.out}")


if __name__ == "__main__":
    main()
