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

``--staged`` (the second pass, docs/benchmarks.md "The outside rig, second pass"): the bench + walking ensemble
(``twin fit BENCH WALK``'s stages; the bench's servo reused from bench-identification.json when it holds that fit)
beside ``--ensemble``'s saved twins, rig walks and GA runs; GA and bo transfer (``--optimizers``, ``--twins``), the
denominator (every claim's 3-walk mean, the design's fastest ``--design-rewalk`` re-walked 3x) and the recording's
trial-equivalents. ``--transfer-only FILE`` adds transfer runs on the twins a staged run saved (another process).
Results: ``benchmarks/results/transfer-staged.json`` (and ``transfer-staged-bo.json``).

    nice -n 10 .venv/bin/python benchmarks/transfer.py --staged --morphologies active --evaluations 60 --workers 2
    nice -n 10 .venv/bin/python benchmarks/transfer.py --staged --transfer-only benchmarks/results/transfer-staged.json \
        --optimizers bo --twins default,fitted --workers 1 --out benchmarks/results/transfer-staged-bo.json

``--calibrated`` (the third pass, docs/benchmarks.md "The outside rig, third pass"): the two passes' saved ensembles widened
on ``twin fit``'s held-out gaits (``fit/spread.py``, ``twin fit --calibrate``), their coverage on the held-out, the unseen
gaits and every claim walked so far, the wider statistics on those gaits, and GA/bo transfer on ``--twins`` (``calibrated
ensemble``, ``calibrated staged``, or the earlier twins). Results: ``benchmarks/results/transfer-calibrated.json``.

    nice -n 10 .venv/bin/python benchmarks/transfer.py --calibrated --morphologies active --optimizers ga --twins "calibrated ensemble"

``--loop`` (the fourth pass, docs/benchmarks.md "The outside rig, fourth pass"): the sim-to-real loop. Round 0 is
``twin_study.py --outside``'s GA runs on the fitted ensemble (``--loop-from``); each run's ``--claims`` best distinct gaits
are walked once on the rig with trial logs, ``twin fit --ensemble`` runs again on the 50 + those logs, the GA (seeds
1..``--transfer-seeds``) runs on the refitted ensemble, its bests walked 3 times; ``--rounds`` refits. ``--loop-pick FILE``
re-walks each run's fastest-walking claim 3 times, ``--loop-unseen FILE`` puts each refitted ensemble on the 30 unseen
gaits. Results: ``benchmarks/results/transfer-loop*.json``.

    nice -n 10 .venv/bin/python benchmarks/twin_study.py --outside --morphologies active,static --walks 3 --workers 2
    nice -n 10 .venv/bin/python benchmarks/transfer.py --loop --morphologies active --evaluations 60 --rounds 1 --workers 2
    nice -n 10 .venv/bin/python benchmarks/transfer.py --loop-pick benchmarks/results/transfer-loop.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import make_optimizer
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.evaluate import RealityEvaluator, TwinEvaluator
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit, physics_value
from hilgait.sim_twin.fit.logs import split_by_genome
from hilgait.sim_twin.fit.replay import Replayer
from hilgait.sim_twin.fit.search import validate
from hilgait.sim_twin.fit.spec import BODY_PARAMS, DEFAULT_PARAMS
from hilgait.sim_twin.fit.spread import calibrate, coverage
from hilgait.sim_twin.outside.spec import OutsidePhysics, load_outside
from hilgait.sim_twin.physics import TwinPhysics, ensemble_fitness, load_physics, parse_physics, save_physics
from hilgait.trial.bench import bench_design
from hilgait.trial.log import TrialRecord
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.identify import BENCH_PARAMS
from hilgait.trials.app.servo_bench import simulated_bench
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


def evolve_on(
    physics: TwinPhysics, morph: str, seed: int, workers: int, pop: int = 16, gens: int = 10, kind: str = "ga",
) -> tuple[np.ndarray, float, float]:
    """The paper's GA (or ``kind``: bo, batches of ``pop``, ``pop * gens`` trials) on ``physics`` (an ensemble: its statistic):
    the best trial's genome, its fitness and speed on the twin."""
    dim = genome_length(morphology(morph))
    opt = make_optimizer(kind, dim, seed, pop, gens)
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
    design: dict[tuple, list[float]] = {}
    for r in logs:
        design.setdefault(tuple(np.round(r.genome, 9)), []).append(r.measured_speed)  # type: ignore[arg-type]
    rewalked = [float(np.mean(v)) for v in design.values() if len(v) > 1]
    known = max([float(np.mean(c["rig_speeds"])) for rows in transfer.values() for c in rows] + [float(measured.max())] + rewalked)
    return {**partial, "transfer_s": transfer_s, "rig_best_known_m_s": known}


STAGED_FIRST_TRIAL = 300_001  # the second pass's claims' rig walks (the first pass's were 200_001 on)
DESIGN_REWALK_FIRST_TRIAL = 400_001  # the design's fastest gaits re-walked for the denominator


def cpu_s() -> float:
    """CPU seconds of this process and its ended children (pool workers: counted once their pool closed)."""
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def staged_case(rig_name: str, morph: str, args: argparse.Namespace, first: dict, save: Callable[[dict], None] = lambda r: None) -> dict:
    """The second pass (issue 19): the bench + walking ensemble (``twin fit BENCH WALK``'s stages: the servo on the bench with
    ``BENCH_PARAMS``, then the body's three on the 50 walks with that servo fixed, K members) beside the first pass's twins
    (``first``: its results, whose ensemble members and rig walks are reused: the same record and trial numbers); transfer by
    ``--optimizers`` on ``--twins``; the denominator: the best 3-walk mean of every claim walked and the design's fastest
    ``--design-rewalk`` gaits re-walked 3 times each. ``save`` after every stage."""
    rig, m = outside(rig_name), morphology(morph)
    out: dict = {"rig": rig_name, "morphology": morph, "members": args.members, "evaluations": args.evaluations,
                 "bench_evaluations": args.bench_evaluations, "cpu_s": {}, "transfer": {}, "load_average": []}

    def stage(name: str, t0: float) -> None:
        out["cpu_s"][name] = round(cpu_s() - t0, 1)
        out["load_average"].append([name, *os.getloadavg()])
        save(out)

    c = cpu_s()
    logs = record(rig, morph, args.gaits, args.rewalk, args.seed)
    bench = simulated_bench(m, rig, bench_design(m))
    out["recording"] = {"walking_trials": len(logs), "bench_trials": len(bench), "bench_logged_s": float(sum(r.t[-1] for r in bench)),
                        "walk_logged_s": float(sum(r.t[-1] for r in logs))}
    stage("record", c)
    c = cpu_s()
    servo = bench_servo(bench, args)
    out["servo_fit"] = {k: physics_value(servo, k) for k in BENCH_PARAMS}
    staged = fit(logs, [f"{rig_name}/{morph}/{i}" for i in range(len(logs))],
                 FitSpec(servo="ax18", params=BODY_PARAMS, evaluations=args.evaluations, workers=args.workers, seed=args.seed, ensemble=args.members),
                 servo)
    out["staged_fit"] = {k: physics_value(staged.physics, k) for k in BODY_PARAMS}
    out["staged_heldout"] = {k: staged.best().validation.get(k) for k in ("spearman", "median_abs_speed_error_m_s", "joint_rms_deg", "loss")}
    out["fit_ensemble"] = staged.ensemble
    out["ensemble_members"] = [mb.to_dict() for mb in staged.physics.ensemble]
    stage("fit", c)
    twins = {**twins_of(first, out["ensemble_members"]), "staged": staged.physics}
    c = cpu_s()
    genomes = np.random.default_rng(args.seed + 1000).uniform(size=(args.unseen, genome_length(m)))  # walk_unseen's gaits
    walks = np.array(first["rig_walks"])  # their rig walks, as the first pass walked them (the same trial numbers)
    assert walks.shape[1] == args.unseen, f"the first pass walked {walks.shape[1]} unseen gaits: give --unseen {walks.shape[1]}"
    measured = walks.mean(axis=0)
    per = member_speeds(staged.physics, morph, genomes)
    u = compare(per.mean(axis=0), measured)
    u.update(inside_range=float(np.mean((measured >= per.min(axis=0)) & (measured <= per.max(axis=0)))),
             median_range_m_s=float(np.median(np.ptp(per, axis=0))), member_spearman=[float(spearmanr(p, measured).statistic) for p in per])
    out["unseen_staged"] = u
    out["unseen_staged_fit"] = compare(per[0], measured)  # member 1: the staged fit itself
    stage("unseen", c)
    print(f"  staged ensemble on the unseen gaits: {u}", flush=True)
    c = cpu_s()
    design: dict[tuple, list[float]] = {}
    for r in logs:
        design.setdefault(tuple(np.round(r.genome, 9)), []).append(r.measured_speed)  # type: ignore[arg-type]
    fastest = sorted(design, key=lambda k: -float(np.mean(design[k])))[: args.design_rewalk]
    walker = RealityEvaluator(morph, TrialConfig(), rig, DESIGN_REWALK_FIRST_TRIAL)
    try:
        out["design_rewalks"] = [{"logged": design[k], "rig_speeds": [walker(np.array(k)).speed for _ in range(3)]} for k in fastest]
    finally:
        walker.close()
    trial_s = out["recording"]["walk_logged_s"] / len(logs)
    out["trial_equivalents"] = {"walking": len(logs), "bench_logged": out["recording"]["bench_logged_s"] / trial_s,
                                "bench_with_moves": (out["recording"]["bench_logged_s"] + BENCH_MOVE_S * len(bench)) / trial_s}

    best_known(first, out)
    stage("design rewalks", c)
    transfer_runs(twins, morph, args, first, out, STAGED_FIRST_TRIAL, stage)
    return out


def best_known(first: dict, out: dict) -> None:
    """The denominator: the best 3-walk mean of every claim walked (both passes) and of the design's re-walked gaits."""
    claims = [np.mean(c["rig_speeds"]) for rows in (*first["transfer"].values(), *out["transfer"].values()) for c in rows]
    out["rig_best_3walk_mean_m_s"] = float(max([*claims, *(np.mean(d["rig_speeds"]) for d in out.get("design_rewalks", []))]))


def transfer_runs(twins: dict[str, TwinPhysics], morph: str, args: argparse.Namespace, first: dict, out: dict, first_trial: int,
                  stage: Callable[[str, float], None]) -> None:
    """``--optimizers`` x ``--transfer-seeds`` x ``--twins`` (seed-major: a run stopped early has every twin at the first
    seeds), each run's best walked 3 times on the rig (trials ``first_trial`` on, in order); the first pass's GA runs reused."""
    rig_walker = RealityEvaluator(morph, TrialConfig(), outside(out["rig"]), first_trial)
    try:
        for kind in args.optimizers.split(","):
            for seed in range(1, args.transfer_seeds + 1):
                for name in args.twins.split(","):
                    if kind == "ga" and name != "staged" and name in first["transfer"]:
                        continue  # walked in the first pass (its GA on the same twins and seeds): reused
                    if any(r["seed"] == seed for r in out["transfer"].get(f"{kind} {name}", [])):
                        continue  # walked by an earlier run of this pass (its saved results)
                    c = cpu_s()
                    g, f, v = evolve_on(twins[name], morph, seed, args.workers, args.ga_pop, args.ga_gens, kind)
                    rewalks = [rig_walker(g).speed for _ in range(3)]
                    out["transfer"].setdefault(f"{kind} {name}", []).append(
                        {"seed": seed, "twin_fitness": f, "twin_speed": v, "rig_speeds": rewalks, "genome": g.tolist()})
                    print(f"  {kind} on {name} seed {seed}: claims {v:.3f} m/s on its twin, walks {np.mean(rewalks):.3f} on the rig", flush=True)
                    best_known(first, out)
                    stage(f"{kind} {name} seed {seed}", c)
    finally:
        rig_walker.close()


def twins_of(first: dict, staged_members: list[dict]) -> dict[str, TwinPhysics]:
    """The four twins: default, the first pass's fit and ensemble, the staged (bench + walking) ensemble."""
    members = first["ensemble_members"]
    return {
        "default": TwinPhysics(), "fitted": parse_physics(members[0], "the first pass's fit"),
        "ensemble": parse_physics({**members[0], "ensemble": members}, "the first pass's ensemble"),
        "staged": parse_physics({**staged_members[0], "ensemble": staged_members}, "the staged ensemble"),
    }


def transfer_only(rig_name: str, morph: str, args: argparse.Namespace, first: dict, save: Callable[[dict], None]) -> dict:
    """More transfer runs on the twins a ``--staged`` run saved (``--transfer-only FILE``: no record, no fit), its rig walks
    numbered from ``--rig-first-trial``: the same functions, another process."""
    done = next(x for x in json.loads(args.transfer_only.read_text()) if (x["rig"], x["morphology"]) == (rig_name, morph))
    saved = [x for x in (json.loads(args.out.read_text()) if args.out and args.out.exists() else [])
             if (x["rig"], x["morphology"], x.get("from")) == (rig_name, morph, args.transfer_only.name)]
    out: dict = saved[0] if saved else {"rig": rig_name, "morphology": morph, "from": str(args.transfer_only.name), "cpu_s": {}, "transfer": {},
                                        "load_average": [], "rig_first_trial": args.rig_first_trial}  # an earlier run's seeds are kept, not re-run

    def stage(name: str, t0: float) -> None:
        out["cpu_s"][name] = round(cpu_s() - t0, 1)
        out["load_average"].append([name, *os.getloadavg()])
        save(out)

    runs = sum(len(v) for v in out["transfer"].values())  # a resumed run's rig walks numbered after the earlier ones'
    transfer_runs(twins_of(first, done["ensemble_members"]), morph, args, first, out, args.rig_first_trial + 10 * runs, stage)
    return out


CALIBRATED_FIRST_TRIAL = 600_001  # the third pass's claims' rig walks
STATISTICS = ("mean", "mean-std", "mean-2std", "q25", "q0")  # the wider statistics compared on the gaits walked so far


def third_case(rig_name: str, morph: str, args: argparse.Namespace, first: dict, save: Callable[[dict], None]) -> dict:
    """The third pass (issue 19): the first two passes' ensembles widened on ``twin fit``'s held-out gaits (``fit/spread.py``,
    what ``twin fit --calibrate`` does after its bootstrap: the same logs, split and members, so the same result), their
    coverage before and after on the held-out and the 30 unseen gaits, the wider statistics on every gait walked 3 times so
    far, then ``--optimizers`` on ``--twins`` (trials 600 001 on). Stages already in ``args.out`` are reused; ``save`` after each."""
    res = Path(__file__).parent / "results"
    staged = next(x for x in json.loads((res / "transfer-staged.json").read_text()) if (x["rig"], x["morphology"]) == (rig_name, morph))
    bo = next(x for x in json.loads((res / "transfer-staged-bo.json").read_text()) if (x["rig"], x["morphology"]) == (rig_name, morph))
    done = [x for x in (json.loads(args.out.read_text()) if args.out.exists() else []) if (x["rig"], x["morphology"]) == (rig_name, morph)]
    out: dict = done[0] if done else {"rig": rig_name, "morphology": morph, "cpu_s": {}, "transfer": {}, "load_average": [], "calibrated": {}}

    def stage(name: str, t0: float) -> None:
        out["cpu_s"][name] = round(cpu_s() - t0, 1)
        out["load_average"].append([name, *os.getloadavg()])
        save(out)

    base = twins_of(first, staged["ensemble_members"])
    params = {"ensemble": DEFAULT_PARAMS, "staged": BODY_PARAMS}  # what each fit searched (the staged: the body's three, the servo fixed)
    genomes = np.random.default_rng(args.seed + 1000).uniform(size=(args.unseen, genome_length(morphology(morph))))
    measured = np.array(first["rig_walks"]).mean(axis=0)
    if not out["calibrated"]:
        c = cpu_s()
        logs = record(outside(rig_name), morph, args.gaits, args.rewalk, args.seed)
        _, test = split_by_genome(logs, FitSpec().holdout, args.seed)
        held = np.array([logs[i].measured_speed for i in test])
        with Replayer(logs, args.workers) as rep:
            def predict(twins: Sequence[TwinPhysics]) -> np.ndarray:
                return np.array([validate(rep, t, test)["predicted_m_s"] for t in twins])

            for name in ("ensemble", "staged"):
                members = list(base[name].members())
                before = predict(members)
                kept, after, record_ = calibrate(members, params[name], before, held, predict)
                per_before = member_speeds(base[name], morph, genomes)
                widened_twin = parse_physics({**kept[0].to_dict(), "ensemble": [m.to_dict() for m in kept]}, f"the widened {name}")
                per_after = per_before if record_["scale"] == 1.0 else member_speeds(widened_twin, morph, genomes)
                out["calibrated"][name] = {
                    "record": record_, "heldout_inside_before": coverage(before, held), "heldout_inside_after": coverage(after, held),
                    "heldout_trials": len(test), "heldout_range_before_m_s": float(np.median(np.ptp(before, axis=0))),
                    "heldout_range_after_m_s": float(np.median(np.ptp(after, axis=0))),
                    "unseen_before": {**compare(per_before.mean(axis=0), measured), "inside_range": coverage(per_before, measured),
                                      "median_range_m_s": float(np.median(np.ptp(per_before, axis=0)))},
                    "unseen_after": {**compare(per_after.mean(axis=0), measured), "inside_range": coverage(per_after, measured),
                                     "median_range_m_s": float(np.median(np.ptp(per_after, axis=0)))},
                    "members": [m.to_dict() for m in kept], "params": list(params[name]),
                    "unseen_member_speeds_before": per_before.tolist(), "unseen_member_speeds_after": per_after.tolist(),
                }
                print(f"  {name}: widened x{record_['scale']:g}; held-out inside {record_['inside_range_tried']}; unseen inside "
                      f"{out['calibrated'][name]['unseen_before']['inside_range']:.0%} -> {out['calibrated'][name]['unseen_after']['inside_range']:.0%}",
                      flush=True)
                stage(f"calibrate {name}", c)
                c = cpu_s()
    twins = {**base, **{f"calibrated {n}": parse_physics({**v["members"][0], "ensemble": v["members"]}, f"the widened {n}")
                        for n, v in out["calibrated"].items()}}
    if args.statistics and "claims_inside_range" not in out.get("statistics", {}).get("ensemble", {}):
        c = cpu_s()
        claims = [c_ for d in (first, staged, bo, out) for rows in d["transfer"].values() for c_ in rows]
        claimed = np.array([c_["genome"] for c_ in claims])
        rig = np.concatenate([measured, [np.mean(c_["rig_speeds"]) for c_ in claims]])
        out["statistics"] = {"gaits": len(rig), "unseen": len(measured), "claims": len(claims), "rig_best_m_s": float(rig.max())}
        for name in ("ensemble", "staged", "calibrated ensemble", "calibrated staged"):
            cal = out["calibrated"][name.removeprefix("calibrated ")]
            unseen_per = np.array(cal["unseen_member_speeds_after" if name.startswith("calibrated") else "unseen_member_speeds_before"])
            per = np.hstack([unseen_per, member_speeds(twins[name], morph, claimed)])  # the unseen gaits' member walks reused
            row: dict = {}
            for st in STATISTICS:
                score = np.array([ensemble_fitness(per[:, j], st) for j in range(per.shape[1])])
                top = np.argsort(-score)[:3]
                row[st] = {"spearman": float(spearmanr(score, rig).statistic), "rig_of_best_m_s": float(rig[top[0]]),
                           "rig_of_top3_m_s": float(rig[top].mean())}
            row["claims_inside_range"] = coverage(per[:, len(measured):], rig[len(measured):])  # at the optimizers' gaits
            row["claims_median_range_m_s"] = float(np.median(np.ptp(per[:, len(measured):], axis=0)))
            row["claims_mean_error_m_s"] = float(np.median(per[:, len(measured):].mean(axis=0) - rig[len(measured):]))
            out["statistics"][name] = row
            print(f"  statistics on {name}: " + ", ".join(f"{k} {v['rig_of_best_m_s']:.3f}" for k, v in row.items() if isinstance(v, dict))
                  + f"; the claims inside the members' range {row['claims_inside_range']:.0%}", flush=True)
            stage(f"statistics {name}", c)
            c = cpu_s()
    transfer_runs(twins, morph, args, first, out, CALIBRATED_FIRST_TRIAL + 10 * sum(len(v) for v in out["transfer"].values()), stage)
    claims = [np.mean(c_["rig_speeds"]) for d in (first, staged, bo, out) for rows in d["transfer"].values() for c_ in rows]
    out["rig_best_3walk_mean_m_s"] = float(max([*claims, *(np.mean(d["rig_speeds"]) for d in staged["design_rewalks"])]))
    save(out)
    return out


LOOP_CLAIM_TRIAL = 920_000  # --loop: the claims' logged rig walks (added to the fit's logs), trials 920 001 on
LOOP_MEASURE_TRIAL = 930_000  # --loop: each run's best walked 3 times (the transfer figure), trials 930 001 on
LOOP_STUDY_REWALK = 910_001  # twin_study.py --outside: its runs' bests walked at 910 001-910 003


def evolve_claims(physics: TwinPhysics, morph: str, seed: int, workers: int, pop: int, gens: int, claims: int) -> list[dict]:
    """The paper's GA on ``physics`` (an ensemble: its statistic); the run's ``claims`` best distinct genomes by fitness (the
    first is the run's best, what ``evolve_on`` returns), with their fitness and speed on the twin."""
    dim = genome_length(morphology(morph))
    opt = make_optimizer("ga", dim, seed, pop, gens)
    ev = make_evaluator(morph, TrialConfig(), workers, None, physics)
    seen: dict[tuple, dict] = {}
    try:
        while not opt.stop():
            x = opt.ask()
            results = [o.result for o in ev.evaluate(list(x))]
            f = np.array([r.fitness for r in results])  # type: ignore[union-attr]
            opt.tell(x, f)
            for g, fit_, r in zip(x, f, results):
                key = tuple(np.round(g, 9))
                if key not in seen or fit_ > seen[key]["twin_fitness"]:
                    seen[key] = {"genome": g.tolist(), "twin_fitness": float(fit_), "twin_speed": float(r.speed)}  # type: ignore[union-attr]
    finally:
        ev.close()
    return sorted(seen.values(), key=lambda c: -c["twin_fitness"])[:claims]


def study_claims(folder: Path, claims: int) -> list[dict]:
    """Round 0 from ``twin_study.py --outside``'s runs on the fitted ensemble: each run's ``claims`` best distinct genomes (its
    journal's fitness; the first is the run's best), with its label."""
    from hilgait.trials.session.journal import Journal

    out = []
    for run in sorted(p for p in folder.iterdir() if (p / "journal.sqlite").exists()):
        with Journal.open(run) as j:
            rows = sorted((r for r in j.trial_rows() if r["valid"] and not r["failed"]), key=lambda r: (-r["fitness"], r["id"]))
            picked: dict[tuple, dict] = {}
            for r, g in zip(rows, j.genomes([r["id"] for r in rows])):
                key = tuple(np.round(g, 9))
                if key not in picked:
                    picked[key] = {"run": run.name, "genome": g, "twin_fitness": r["fitness"], "twin_speed": r["speed"]}
                if len(picked) == claims:
                    break
        out.append(list(picked.values()))
    return [c for run in out for c in run]


def loop_case(rig_name: str, morph: str, args: argparse.Namespace, save: Callable[[dict], None]) -> dict:
    """The sim-to-real loop (issue 19, fourth pass): the fit's 50 logged trials; round 0: the study's GA runs on the fitted
    ensemble (``--loop-from``), each run's ``--claims`` best walked once on the rig with trial logs; round r: ``twin fit
    --ensemble`` again on the 50 + every earlier round's claim logs (the same spec as the ensemble file: seed 1, K members,
    ``--evaluations``), then the GA (pop x gens, seeds 1..``--transfer-seeds``) on the refitted ensemble, each run's best walked
    3 times on the rig (the transfer figure) and its ``--claims`` best walked once with logs for the next round. Resumable
    from ``--out``; saved after every stage."""
    rig = outside(rig_name)
    done = [x for x in (json.loads(args.out.read_text()) if args.out.exists() else []) if (x["rig"], x["morphology"]) == (rig_name, morph)]
    out: dict = done[0] if done else {"rig": rig_name, "morphology": morph, "members": args.members, "evaluations": args.evaluations,
                                      "claims_per_run": args.claims, "pop": args.ga_pop, "gens": args.ga_gens, "rounds": [],
                                      "cpu_s": {}, "load_average": []}

    def stage(name: str, t0: float) -> None:
        out["cpu_s"][name] = round(cpu_s() - t0, 1)
        out["load_average"].append([name, *os.getloadavg()])
        save(out)

    def walk_logged(claims: list[dict]) -> list[TrialRecord]:
        """The claims' logged rig walks (trial numbers stored on each claim: a resumed run re-walks the same draws)."""
        logs = []
        for cl in claims:
            walker = LoggedReality(morph, TrialConfig(), rig, cl["rig_trial"])  # type: ignore[arg-type]
            try:
                o = walker.walk(np.asarray(cl["genome"], dtype=float))
            finally:
                walker.close()
            cl["rig_speed"] = float(o.result.speed)  # type: ignore[union-attr]
            logs.append(o.log)
        return logs  # type: ignore[return-value]

    c = cpu_s()
    logs = record(rig, morph, args.gaits, args.rewalk, args.seed)
    if not out["rounds"]:
        claims = study_claims(args.loop_from, args.claims)
        for i, cl in enumerate(claims):
            cl["rig_trial"] = LOOP_CLAIM_TRIAL + 1 + i
        out["rounds"].append({"round": 0, "source": str(args.loop_from), "claims": claims})
    extra = [walk_logged(r["claims"]) for r in out["rounds"]]  # each round's claim logs
    stage("record + claim walks", c)
    while len(out["rounds"]) <= args.rounds or len(out["rounds"][-1].get("runs", [])) < args.transfer_seeds:
        if len(out["rounds"][-1].get("runs", [None] * args.transfer_seeds)) < args.transfer_seeds:  # a round stopped early: resumed
            rnd = out["rounds"][-1]
            ens = load_physics(args.out.with_name(rnd["twin"]))
            extra.pop()
        else:
            k = len(out["rounds"])
            c = cpu_s()
            all_logs = logs + [x for e in extra for x in e]
            budget = {} if args.evaluations is None else {"evaluations": args.evaluations}
            spec = FitSpec(workers=args.workers, seed=args.seed, ensemble=args.members, **budget)
            report = fit(all_logs, [f"{rig_name}/{morph}/{i}" for i in range(len(all_logs))], spec)
            twin_path = args.out.with_name(f"{args.out.stem}-{morph}-round{k}.toml")
            save_physics(report.physics, twin_path)
            ens = report.physics
            prev = [cl for r in out["rounds"] for cl in r["claims"]]
            per = member_speeds(ens, morph, np.array([cl["genome"] for cl in prev]))
            walked = np.array([cl["rig_speed"] for cl in prev])
            rnd = {"round": k, "trials": len(all_logs), "twin": twin_path.name, "fit_ensemble": report.ensemble,
                   "fitted": {p: physics_value(ens, p) for p in report.best().params},
                   "heldout": {q: report.best().validation.get(q) for q in ("spearman", "median_abs_speed_error_m_s", "loss")},
                   "earlier_claims": {"inside_range": coverage(per, walked), "median_error_m_s": float(np.median(per.mean(axis=0) - walked)),
                                      "member_speeds": per.tolist()},
                   "runs": [], "claims": []}
            out["rounds"].append(rnd)
            stage(f"round {k} fit", c)
        logged: list[TrialRecord] = []
        for seed in range(len(rnd["runs"]) + 1, args.transfer_seeds + 1):
            c = cpu_s()
            claims = evolve_claims(ens, morph, seed, args.workers, args.ga_pop, args.ga_gens, args.claims)
            first = LOOP_MEASURE_TRIAL + 1 + 3 * sum(len(r.get("runs", [])) for r in out["rounds"])
            walker = RealityEvaluator(morph, TrialConfig(), rig, first)
            try:
                rig_speeds = [float(walker(np.asarray(claims[0]["genome"])).speed) for _ in range(3)]
            finally:
                walker.close()
            base = LOOP_CLAIM_TRIAL + 1 + sum(len(r["claims"]) for r in out["rounds"])
            for i, cl in enumerate(claims):
                cl.update(seed=seed, rig_trial=base + i)
            logged += walk_logged(claims)  # their logs join the next round's fit
            rnd["runs"].append({"seed": seed, **claims[0], "rig_speeds": rig_speeds, "rig_first_trial": first})
            rnd["claims"] += claims
            print(f"  round {rnd['round']} seed {seed}: claims {claims[0]['twin_speed']:.3f} m/s, walks {np.mean(rig_speeds):.3f} on the rig; "
                  f"its {len(claims)} claims walk {[round(cl['rig_speed'], 3) for cl in claims]}", flush=True)
            stage(f"round {rnd['round']} GA seed {seed}", c)
        extra.append(walk_logged(rnd["claims"]) if not logged or len(logged) != len(rnd["claims"]) else logged)
    return out


LOOP_PICK_TRIAL = 940_000  # --loop-pick: each run's best-walking claim walked 3 more times, trials 940 001 on


def loop_pick(loop: dict, morph: str) -> list[dict]:
    """Another use of the same rig trials: of each run's claims (walked once, logged), keep the one the rig walked fastest and
    walk it 3 more times (fresh trial numbers): the transfer of "walk the twin's best few, keep the rig's best"."""
    rig, out, n = outside(loop["rig"]), [], 0
    for rnd in loop["rounds"]:
        runs: dict = {}
        for cl in rnd["claims"]:
            runs.setdefault(cl.get("seed", cl.get("run")), []).append(cl)
        for run, claims in runs.items():
            pick = max(claims, key=lambda c: c["rig_speed"])
            walker = RealityEvaluator(morph, TrialConfig(), rig, LOOP_PICK_TRIAL + 1 + 3 * n)
            try:
                walks = [float(walker(np.asarray(pick["genome"], dtype=float)).speed) for _ in range(3)]
            finally:
                walker.close()
            n += 1
            out.append({"round": rnd["round"], "run": run, "claim_walks": [c["rig_speed"] for c in claims], "picked_twin_speed": pick["twin_speed"],
                        "picked_first_walk": pick["rig_speed"], "rig_speeds": walks, "genome": pick["genome"]})
            print(f"  round {rnd['round']} run {run}: claims walk {[round(c['rig_speed'], 3) for c in claims]}; the fastest re-walks {np.mean(walks):.3f}",
                  flush=True)
    return out


def loop_unseen(loop: dict, morph: str, args: argparse.Namespace) -> dict:
    """Each refitted ensemble of ``--loop`` on the first pass's 30 unseen gaits (their saved 3 rig walks): the members' mean's
    Spearman and errors, and how often the rig's mean falls inside the members' range (round 0: the first pass's numbers)."""
    first = next(x for x in json.loads((Path(__file__).parent / "results" / "transfer-ensemble.json").read_text())
                 if (x["rig"], x["morphology"]) == (loop["rig"], morph))
    genomes = np.random.default_rng(args.seed + 1000).uniform(size=(args.unseen, genome_length(morphology(morph))))
    measured = np.array(first["rig_walks"]).mean(axis=0)
    out = {"round 0": first["unseen_by_twin"]["ensemble"]}
    for rnd in loop["rounds"][1:]:
        per = member_speeds(load_physics(args.loop_unseen.with_name(rnd["twin"])), morph, genomes)
        out[f"round {rnd['round']}"] = {**compare(per.mean(axis=0), measured), "inside_range": coverage(per, measured),
                                        "median_range_m_s": float(np.median(np.ptp(per, axis=0))),
                                        "member_spearman": [float(spearmanr(p, measured).statistic) for p in per]}
        print(f"  round {rnd['round']}: {out['round ' + str(rnd['round'])]}", flush=True)
    return out


BENCH_MOVE_S = 1.5  # the bench's move into each trial's start pose (docs/twin.md), servo time the log does not hold


def bench_servo(bench: list[TrialRecord], args: argparse.Namespace) -> TwinPhysics:
    """The bench's servo fit (``BENCH_PARAMS``, ``--bench-evaluations``, seed 1): bench_identification.py's own, when its results
    hold that fit of the same bench (deterministic: the same logs, spec and seed), else fitted here."""
    saved = Path(__file__).parent / "results" / "bench-identification.json"
    done = json.loads(saved.read_text()) if saved.exists() else {}
    servo = done.get("servo fit with loads", {}).get("params", {})
    if done.get("evaluations") == args.bench_evaluations and args.seed == 1 and set(servo) == set(BENCH_PARAMS) and done["bench"]["trials"] == len(bench):
        print(f"  the bench's servo: reused from {saved.name}", flush=True)
        return TwinPhysics(servo="ax18").with_values(**servo)
    rep = fit(bench, [f"bench-{i}" for i in range(len(bench))],
              FitSpec(params=BENCH_PARAMS, evaluations=args.bench_evaluations, workers=args.workers, seed=args.seed, ensemble=0), TwinPhysics(servo="ax18"))
    return rep.physics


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
    ap.add_argument("--staged", action="store_true", help="the second pass: the bench + walking ensemble beside --ensemble's results (reused)")
    ap.add_argument("--bench-evaluations", type=int, default=36)
    ap.add_argument("--optimizers", default="ga,bo")
    ap.add_argument("--twins", default="default,fitted,ensemble,staged")
    ap.add_argument("--design-rewalk", type=int, default=5)
    ap.add_argument("--transfer-only", type=Path, default=None, metavar="STAGED_JSON", help="--staged: transfer runs only, on the twins that file saved")
    ap.add_argument("--rig-first-trial", type=int, default=500_001, help="--transfer-only: the claims' rig walks' first trial number")
    ap.add_argument("--calibrated", action="store_true", help="the third pass: the ensembles widened on the held-out gaits, the wider "
                    "statistics, transfer on --twins (e.g. 'calibrated ensemble,calibrated staged')")
    ap.add_argument("--no-statistics", dest="statistics", action="store_false", help="--calibrated: skip the wider statistics' comparison")
    ap.add_argument("--loop", action="store_true", help="the fourth pass: the sim-to-real loop on the fitted ensemble (--loop-from: round 0's runs)")
    ap.add_argument("--loop-from", type=Path, default=Path("/tmp/twin_study-outside/ensemble-active/active"),
                    help="--loop: the folder of round 0's GA runs on the fitted ensemble (twin_study.py --outside's)")
    ap.add_argument("--rounds", type=int, default=1, help="--loop: refits after round 0")
    ap.add_argument("--claims", type=int, default=3, help="--loop: each run's best distinct gaits walked once with logs")
    ap.add_argument("--loop-pick", type=Path, default=None, metavar="LOOP_JSON", help="each loop run's fastest-walking claim walked 3 more times")
    ap.add_argument("--loop-unseen", type=Path, default=None, metavar="LOOP_JSON", help="each refitted ensemble on the 30 unseen gaits")
    args = ap.parse_args()
    started = time.monotonic()
    if args.loop_unseen:
        loops = json.loads(args.loop_unseen.read_text())
        res = [{"rig": x["rig"], "morphology": x["morphology"], "unseen": loop_unseen(x, x["morphology"], args)} for x in loops]
        (args.out or args.loop_unseen.with_name(f"{args.loop_unseen.stem}-unseen.json")).write_text(json.dumps(res, indent=1, default=float) + "\n")
        return
    if args.loop_pick:
        loops = json.loads(args.loop_pick.read_text())
        picks = [{"rig": x["rig"], "morphology": x["morphology"], "picks": loop_pick(x, x["morphology"])} for x in loops]
        (args.out or args.loop_pick.with_name(f"{args.loop_pick.stem}-pick.json")).write_text(json.dumps(picks, indent=1, default=float) + "\n")
        return
    if args.loop:
        args.out = args.out or Path(__file__).parent / "results" / "transfer-loop.json"
        for rig in args.rigs.split(","):
            for morph in args.morphologies.split(","):
                def save_loop(r: dict, out: Path = args.out) -> None:
                    kept = [x for x in (json.loads(out.read_text()) if out.exists() else []) if (x["rig"], x["morphology"]) != (r["rig"], r["morphology"])]
                    out.write_text(json.dumps([*kept, r], indent=1, default=float) + "\n")

                loop_case(rig, morph, args, save_loop)
        print(f"total {(time.monotonic() - started) / 60:.1f} min; {args.out}")
        return
    if args.calibrated:
        first_path = Path(__file__).parent / "results" / "transfer-ensemble.json"
        args.out = args.out or Path(__file__).parent / "results" / "transfer-calibrated.json"
        for rig in args.rigs.split(","):
            for morph in args.morphologies.split(","):
                first = next(x for x in json.loads(first_path.read_text()) if (x["rig"], x["morphology"]) == (rig, morph))

                def save_third(r: dict, out: Path = args.out) -> None:
                    kept = [x for x in (json.loads(out.read_text()) if out.exists() else []) if (x["rig"], x["morphology"]) != (r["rig"], r["morphology"])]
                    out.write_text(json.dumps([*kept, r], indent=1, default=float) + "\n")

                r = third_case(rig, morph, args, first, save_third)
                print(f"  rig's best 3-walk mean so far {r['rig_best_3walk_mean_m_s']:.3f} m/s", flush=True)
        print(f"total {(time.monotonic() - started) / 60:.1f} min; {args.out}")
        return
    if args.staged:
        first_path = Path(__file__).parent / "results" / "transfer-ensemble.json"
        out = args.out or Path(__file__).parent / "results" / "transfer-staged.json"
        for rig in args.rigs.split(","):
            for morph in args.morphologies.split(","):
                first = next(x for x in json.loads(first_path.read_text()) if (x["rig"], x["morphology"]) == (rig, morph))

                def save_staged(r: dict, out: Path = out) -> None:
                    kept = [x for x in (json.loads(out.read_text()) if out.exists() else []) if (x["rig"], x["morphology"]) != (r["rig"], r["morphology"])]
                    out.parent.mkdir(parents=True, exist_ok=True)
                    out.write_text(json.dumps([*kept, r], indent=1, default=float) + "\n")

                (transfer_only if args.transfer_only else staged_case)(rig, morph, args, first, save_staged)
        print(f"total {(time.monotonic() - started) / 60:.1f} min; {out}")
        return
    args.out = args.out or Path(__file__).parent / "results" / ("transfer-ensemble.json" if args.ensemble else "transfer.json")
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
