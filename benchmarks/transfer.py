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

``--ensemble`` (issue 19 items 3-5): the same record and unseen gaits, the fit
with its ensemble (``--members`` K, a bootstrap over the gaits), and a
domain-randomized ensemble of the default twin (``[randomize] members = K``);
each predicts the unseen gaits (an ensemble by its members' mean speed, and
how often the rig's mean falls inside the members' range), then **transfer**:
the paper's GA (pop 16 x 10, ``--transfer-seeds``) on each twin (an ensemble:
every genome on every member, fitness = the file's statistic, mean - 1 std),
each run's best trial walked 3 times on the rig, as a fraction of the rig's best
known gait (the best rig mean of every claim re-walked here, of the unseen
gaits and of the logged design's re-walked gaits). Results:
``benchmarks/results/transfer-ensemble.json``.

    nice .venv/bin/python benchmarks/transfer.py --ensemble --morphologies active --evaluations 60
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import make_optimizer
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.evaluate import RealityEvaluator, TwinEvaluator
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit, physics_value
from hilgait.sim_twin.outside.spec import OutsidePhysics, load_outside
from hilgait.sim_twin.physics import TwinPhysics, parse_physics
from hilgait.trial.log import TrialRecord
from hilgait.trial.plan import TrialConfig
from hilgait.trials.evaluation.twin import make_evaluator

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


def walk_unseen(rig: OutsidePhysics, morph: str, args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """``args.unseen`` random gaits (seeded apart from the recorded ones), each walked ``args.walks`` times on the rig:
    (genomes, speeds per walk and gait)."""
    genomes = np.random.default_rng(args.seed + 1000).uniform(size=(args.unseen, genome_length(morphology(morph))))
    walker = RealityEvaluator(morph, TrialConfig(), rig, UNSEEN_FIRST_TRIAL)
    try:
        return genomes, np.array([[walker(g).speed for g in genomes] for _ in range(args.walks)])
    finally:
        walker.close()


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
    genomes, walks = walk_unseen(rig, morph, args)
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


TRANSFER_FIRST_TRIAL = 200_001  # the claims' rig walks


def member_speeds(physics: TwinPhysics, morph: str, genomes: np.ndarray) -> np.ndarray:
    """(K, n): each member's speed for each genome."""
    return np.array([speeds(TwinEvaluator(morph, TrialConfig(), physics=m), genomes) for m in physics.members()])


def evolve_on(physics: TwinPhysics, morph: str, seed: int, workers: int, pop: int = 16, gens: int = 10) -> tuple[np.ndarray, float, float]:
    """The paper's GA on ``physics`` (an ensemble: its statistic): the best trial's genome, its fitness and speed on the twin."""
    dim = genome_length(morphology(morph))
    opt = make_optimizer("ga", dim, seed, pop, gens)
    ev = make_evaluator(morph, TrialConfig(), workers, None, physics)
    best: tuple[np.ndarray, float, float] = (np.zeros(dim), -math.inf, math.nan)
    try:
        while not opt.stop():
            x = opt.ask()
            results = [o.result for o in ev.evaluate(list(x))]
            f = np.array([r.fitness for r in results])  # type: ignore[union-attr]
            opt.tell(x, f)
            k = int(np.argmax(f))
            if f[k] > best[1]:
                best = (x[k].copy(), float(f[k]), float(results[k].speed))  # type: ignore[union-attr]
    finally:
        ev.close()
    return best


def ensemble_case(rig_name: str, morph: str, args: argparse.Namespace, save: Callable[[dict], None] = lambda r: None) -> dict:
    """The ensemble rows for one rig and morphology; ``save`` is called with the results so far after each stage (a long run
    keeps what it measured)."""
    rig = outside(rig_name)
    t = time.monotonic()
    logs = record(rig, morph, args.gaits, args.rewalk, args.seed)
    record_s = time.monotonic() - t
    spec = FitSpec(workers=args.workers, seed=args.seed, ensemble=args.members, **({} if args.evaluations is None else {"evaluations": args.evaluations}))
    report = fit(logs, [f"{rig_name}/{morph}/{i}" for i in range(len(logs))], spec)
    twins = {
        "default": TwinPhysics(), "fitted": report.physics.centre(), "ensemble": report.physics,
        "randomized": parse_physics({"randomize": {"members": args.members, "seed": 0}}, "domain randomization"),
    }
    genomes, walks = walk_unseen(rig, morph, args)
    measured = walks.mean(axis=0)
    unseen: dict[str, dict] = {}
    for name, phys in twins.items():
        per = member_speeds(phys, morph, genomes)
        unseen[name] = compare(per.mean(axis=0), measured)
        if len(per) > 1:
            unseen[name]["inside_range"] = float(np.mean((measured >= per.min(axis=0)) & (measured <= per.max(axis=0))))
            unseen[name]["median_range_m_s"] = float(np.median(np.ptp(per, axis=0)))
            unseen[name]["member_spearman"] = [float(spearmanr(p, measured).statistic) for p in per]
    transfer: dict[str, list[dict]] = {}
    partial = {
        "rig": rig_name, "morphology": morph, "trials": len(logs), "unseen": args.unseen, "walks": args.walks, "members": args.members,
        "record_s": record_s, "fit_s": report.wall_time_s, "evaluations": spec.evaluations, "unseen_by_twin": unseen,
        "rig_walk1_vs_walk2": float(spearmanr(walks[0], walks[1]).statistic), "fit_ensemble": report.ensemble, "transfer": transfer,
        "ensemble_members": [m.to_dict() for m in report.physics.ensemble], "rig_walks": walks.tolist(),
    }
    save(partial)
    rig_walker = RealityEvaluator(morph, TrialConfig(), rig, TRANSFER_FIRST_TRIAL)
    t = time.monotonic()
    try:
        for name, phys in twins.items():
            transfer[name] = []
            for seed in range(1, args.transfer_seeds + 1):
                g, f, v = evolve_on(phys, morph, seed, args.workers, args.ga_pop, args.ga_gens)
                rewalks = [rig_walker(g).speed for _ in range(3)]
                transfer[name].append({"seed": seed, "twin_fitness": f, "twin_speed": v, "rig_speeds": rewalks, "genome": g.tolist()})
                print(f"  {name} seed {seed}: claims {v:.3f} m/s on its twin, walks {np.mean(rewalks):.3f} on the rig", flush=True)
                save(partial)
    finally:
        rig_walker.close()
    transfer_s = time.monotonic() - t
    design = {}
    for r in logs:
        design.setdefault(tuple(np.round(r.genome, 9)), []).append(r.measured_speed)  # type: ignore[arg-type]
    rewalked = [float(np.mean(v)) for v in design.values() if len(v) > 1]
    known = max([float(np.mean(c["rig_speeds"])) for rows in transfer.values() for c in rows] + [float(measured.max())] + rewalked)
    return {**partial, "transfer_s": transfer_s, "rig_best_known_m_s": known}


def ensemble_rows(r: dict) -> list[str]:
    name = f"{r['rig']} / {r['morphology']}"
    u = r["unseen_by_twin"]
    cells = " | ".join(fmt(u[k]["spearman"], "{:.2f}") for k in ("default", "fitted", "ensemble", "randomized"))
    errs = " | ".join(fmt(u[k]["median_abs_speed_error_m_s"], "{:.3f}") for k in ("default", "fitted", "ensemble", "randomized"))
    out = [
        f"| {name}: Spearman on the {r['unseen']} unseen gaits | {cells} | {fmt(r['rig_walk1_vs_walk2'], '{:.2f}')} |",
        f"| {name}: median abs. speed error (m/s) | {errs} | |",
        f"| {name}: rig mean inside the members' range | | | {fmt(u['ensemble'].get('inside_range'), '{:.0%}')} "
        f"| {fmt(u['randomized'].get('inside_range'), '{:.0%}')} | |",
    ]
    known = r["rig_best_known_m_s"]
    for k in ("default", "fitted", "ensemble", "randomized"):
        runs = r["transfer"][k]
        claims = " ".join(f"{c['twin_speed']:.3f}" for c in runs)
        walks = " ".join(f"{np.mean(c['rig_speeds']):.3f}" for c in runs)
        frac = np.mean([np.mean(c["rig_speeds"]) for c in runs]) / known
        out.append(f"| {name}, evolved on the {k} twin | {claims} | {walks} | {frac:.0%} |")
    return out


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
    ap.add_argument("--out", type=Path, default=None, help="default results/transfer.json (--ensemble: transfer-ensemble.json)")
    ap.add_argument("--ensemble", action="store_true", help="the ensemble rows: fitted ensemble, domain randomization, transfer")
    ap.add_argument("--members", type=int, default=5)
    ap.add_argument("--transfer-seeds", type=int, default=3)
    ap.add_argument("--ga-pop", type=int, default=16)
    ap.add_argument("--ga-gens", type=int, default=10)
    args = ap.parse_args()
    args.out = args.out or Path(__file__).parent / "results" / ("transfer-ensemble.json" if args.ensemble else "transfer.json")
    started = time.monotonic()
    if args.ensemble:
        results = json.loads(args.out.read_text()) if args.out.exists() else []
        for rig in args.rigs.split(","):
            for morph in args.morphologies.split(","):
                def save(r: dict, rig: str = rig, morph: str = morph, results: list = results) -> None:
                    kept = [x for x in results if (x["rig"], x["morphology"]) != (rig, morph)] + [r]
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(kept, indent=1, default=float) + "\n")

                r = ensemble_case(rig, morph, args, save)
                save(r)
                results = [x for x in results if (x["rig"], x["morphology"]) != (rig, morph)] + [r]
                print("| case | default | fitted | ensemble | randomized | rig itself |\n|---|---|---|---|---|---|")
                print("\n".join(ensemble_rows(r)), flush=True)
                print(f"  (record {r['record_s'] / 60:.1f} min, fit {r['fit_s'] / 60:.1f} min, transfer {r['transfer_s'] / 60:.1f} min; "
                      f"rig's best known {r['rig_best_known_m_s']:.3f} m/s; fit's ensemble report {r['fit_ensemble']})", flush=True)
        print(f"total {(time.monotonic() - started) / 60:.1f} min; {args.out}")
        return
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
