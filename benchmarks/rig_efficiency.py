"""Few-trial optimization on a rig that is not the twin (docs/benchmarks.md, "Few-trial optimization on a rig that is not the twin").

The "rig" is a reality rig of docs/twin.md (default ``examples/reality/soft.toml``,
active ankle): another servo law, masses and friction than the optimizer's twin,
and per-trial variation (ground friction, hub drag, servo warmth drawn per
trial), walked on the fast reality path (``LoggedReality``: the virtual rig's
physics without pty, bus or wall clock). Every method gets 400 rig trials:

* ``bo+fitted``: BO whose prior is a twin fitted (``twin fit``, default budget) on
  50 logged trials of this rig (the ``twin record`` design: 40 Latin-hypercube
  gaits, the 10 fastest walked again; walked with their own trial numbers).
  Those 50 recording trials are rig time too: the table says so.
* ``bo+default``: BO whose prior is the default (stiff-servo) twin.
* ``bo``: BO without a prior (a Latin hypercube initial design).
* ``ga16``, ``cmaes`` (pycma's default population, 10), ``random`` (pop 16),
  ``optuna-tpe`` (batch 4) and ``optuna-cmaes`` (population 10), both Optuna as it
  ships (``pip install 'hilgait[optuna]'``).

BO asks batches of 4 (a rig walks one trial at a time; 4 keeps the ask cost
per trial small). A prior is 2,000 Latin-hypercube candidates (the session's
default) walked on the prior's twin before any run, the same set for every
seed (it is the twin's, not the rig's, and costs minutes to walk).

**What each method claims.** At every batch boundary each method names its
best gait: BO the observed genome with the best GP posterior mean
(``BayesOpt.best``); the others the genome with the best mean fitness over
its walks so far (a GA elite that was walked again is averaged; a genome
walked once is its single walk). The claimed gait's **rig speed** is the mean
of 5 fresh re-walks on the rig (trial numbers of their own, the same five for
every gait: common random numbers, so two methods' claims are compared on the
same five rig conditions; cached per genome).

**Invalid trials.** The fast path has no bus, battery or thermal model, so the
only invalid trial it can show is one the rig's stall watch
(``robot.safety.blocked_joints``, the rule the driver applies) would have
stopped: a servo at its torque limit without moving for 1.5 s. Such a trial is
checked from its tick log after the walk, costs its trial, and its genome is
told as failed (NaN for an optimizer that accepts infeasible genomes, else the
standing score the session tells; a real session would first retry it).

Results go to --out (one JSON entry per method x seed, so an interrupted run
or a later ``--methods optuna-tpe`` call adds to it); the report is a Markdown
table and docs/img/rig_efficiency.png.

    .venv/bin/python benchmarks/rig_efficiency.py --seeds 1 2 3 4 5 --workers 2
    .venv/bin/python benchmarks/rig_efficiency.py --methods optuna-tpe --seeds 1 2 3   # adds to the results
    .venv/bin/python benchmarks/rig_efficiency.py --report-only
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits
from twin_fit import reality, record

from hilgait.gait.genome import genome_length
from hilgait.morphology import AX18_STALL_TORQUE_NM, morphology
from hilgait.optimizer import Prior, make_optimizer
from hilgait.optimizer.bo import BayesOpt
from hilgait.robot.safety import SafetyPolicy, StallWatch, Telemetry, blocked_joints
from hilgait.sim_twin.evaluate import RealityEvaluator
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit
from hilgait.sim_twin.physics import TwinPhysics, load_physics, physics_setting, save_physics
from hilgait.trial.log import TrialRecord
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import standing_result
from hilgait.trials.app.plots import sample_efficiency_plot
from hilgait.trials.app.prior import twin_prior
from hilgait.trials.session.settings import SessionSettings

# method -> (optimizer kind, pop (None: the optimizer's default), prior twin)
METHODS: dict[str, tuple[str, int | None, str | None]] = {
    "bo+fitted": ("bo", 4, "fitted"),
    "bo+default": ("bo", 4, "default"),
    "bo": ("bo", 4, None),
    "ga16": ("ga", 16, None),
    "cmaes": ("cmaes", None, None),
    "random": ("random", 16, None),
    "optuna-tpe": ("optuna-tpe", 4, None),
    "optuna-cmaes": ("optuna-cmaes", None, None),
}
CHECKPOINTS = (10, 20, 30, 50, 100, 200, 400)
BUDGET = 400
REWALKS = 5
REWALK_TRIAL0 = 900_000_001  # the re-walks' trial numbers: apart from every run's (seed * 100,000 + k) and the recording's
RECORD_TRIAL0 = 800_000_001
PRIOR_SEED = 7  # the candidate set's seed (SessionSettings.seed for twin_prior)
RECORD_GAITS, RECORD_REWALK, RECORD_SEED = 40, 10, 1
TARGET_FRACTION = 0.95
RESULTS = Path(__file__).parent / "results"


# -- the rig's safety watch, applied to a walked trial's log ---------------------------------
def stopped_by_stall_watch(log: TrialRecord, policy: SafetyPolicy = SafetyPolicy(), torque_limit_nm: float = AX18_STALL_TORQUE_NM) -> bool:
    """Whether the driver's stall watch would have stopped this trial (each tick's reads against the goal in effect)."""
    n = log.q.shape[1]
    watch = StallWatch.idle(n)
    for k in range(1, log.ticks):
        tel = Telemetry(
            t=float(log.t[k]), ids=tuple(range(n)), temperature_c=np.zeros(n), voltage_v=np.full(n, 12.0), load_nm=log.load[k].astype(float),
            sampled_t=log.q_t[k].astype(float), position_rad=log.q[k].astype(float), goal_rad=log.goal[k - 1].astype(float),
        )
        watch, stuck = blocked_joints(watch, tel, policy, torque_limit_nm)
        if stuck.any():
            return True
    return False


# -- the twins the priors come from ----------------------------------------------------------
def fitted_twin(rig: str, morph: str, out: Path, workers: int) -> TwinPhysics:
    """The twin fitted on 50 logged trials of the rig (cached as a twin.toml in ``out``)."""
    path = out / f"fitted-{rig}-{morph}.toml"
    if path.exists():
        return load_physics(path)
    t = time.monotonic()
    logs = record(rig, morph, RECORD_GAITS, RECORD_REWALK, RECORD_SEED, TrialConfig(), first_trial=RECORD_TRIAL0)
    report = fit(logs, [f"{rig}/{morph}/{i}" for i in range(len(logs))], FitSpec(workers=workers, seed=1))
    save_physics(report.physics, path)
    print(f"fitted twin: {len(logs)} rig trials, {(time.monotonic() - t) / 60:.1f} min -> {path}", flush=True)
    return report.physics


def prior_for(name: str, physics: TwinPhysics, morph: str, out: Path, workers: int) -> Prior:
    """The twin's fitness over the candidate set (cached as JSON in ``out``)."""
    path = out / f"prior-{name}-{morph}.json"
    if path.exists():
        return Prior.from_json(json.loads(path.read_text()))
    t = time.monotonic()
    settings = SessionSettings(morphology=morph, optimizer="bo", prior="twin", seed=PRIOR_SEED, twin_physics=physics_setting(physics))
    prior = twin_prior(settings, workers=workers, show=False)
    path.write_text(json.dumps(prior.to_json()))
    print(f"prior {name}: {len(prior)} candidates on the twin, {(time.monotonic() - t) / 60:.1f} min", flush=True)
    return prior


# -- one run ---------------------------------------------------------------------------------
def claimed_best(opt: Any, history: list[dict[str, Any]]) -> tuple[np.ndarray, float]:
    """The gait the method would report now and its estimated fitness (see the module docstring)."""
    if isinstance(opt, BayesOpt) and len(opt.y):
        return opt.best()
    walks: dict[tuple[float, ...], list[float]] = {}
    for h in history:
        if not h["invalid"]:
            walks.setdefault(tuple(h["genome"]), []).append(h["fitness"])
    if not walks:  # every trial so far was stopped: nothing to claim but the first gait walked
        return np.array(history[0]["genome"]), math.nan
    genome = max(walks, key=lambda g: float(np.mean(walks[g])))
    return np.array(genome), float(np.mean(walks[genome]))


def run(method: str, seed: int, rig: str, morph: str, prior: Prior | None, budget: int = BUDGET) -> dict[str, Any]:
    """One method, one seed: ``budget`` rig trials, the claimed best re-walked at every batch boundary."""
    kind, pop, _ = METHODS[method]
    m = morphology(morph)
    dim = genome_length(m)
    pop = pop or 4 + int(3 * math.log(dim))
    config = TrialConfig()
    physics = reality(rig)
    opt = make_optimizer(kind, dim, seed, pop, math.ceil(budget / pop), **({"budget": budget, "prior": prior} if kind == "bo" else {}))
    walker = LoggedReality(morph, config, physics, first_trial=seed * 100_000 + 1)
    checker = RealityEvaluator(morph, config, physics)
    rewalked: dict[tuple[float, ...], dict[str, float]] = {}
    history: list[dict[str, Any]] = []
    curve: list[dict[str, Any]] = []
    ask_s = 0.0
    started = time.monotonic()
    try:
        while len(history) < budget:
            t = time.monotonic()
            x = opt.ask()
            ask_s += time.monotonic() - t
            x = x[: budget - len(history)]
            told = np.empty(len(x))
            for i, g in enumerate(x):
                outcome = walker.walk(g)
                assert outcome.result is not None and outcome.log is not None
                invalid = stopped_by_stall_watch(outcome.log)
                res = outcome.result
                history.append({"genome": g.tolist(), "fitness": res.fitness, "speed": res.speed, "invalid": invalid})
                told[i] = (math.nan if opt.accepts_infeasible else standing_result(config, m, g).fitness) if invalid else res.fitness
            if len(x) == opt.ask().shape[0]:
                t = time.monotonic()
                opt.tell(x, told)
                ask_s += time.monotonic() - t
            genome, estimate = claimed_best(opt, history)
            key = tuple(genome.tolist())
            if key not in rewalked:
                walks = [checker(genome, REWALK_TRIAL0 + k) for k in range(REWALKS)]
                v = np.array([w.speed for w in walks])
                rewalked[key] = {"speed": float(v.mean()), "speed_std": float(v.std(ddof=1)), "fitness": float(np.mean([w.fitness for w in walks]))}
            curve.append({"trials": len(history), "claimed_fitness": estimate, **rewalked[key], "genome": list(key)})
    finally:
        walker.close()
        checker.close()
    return {
        "method": method, "seed": seed, "rig": rig, "morphology": morph, "pop": pop, "curve": curve,
        "invalid": int(sum(h["invalid"] for h in history)), "trials": len(history),
        "best_single_walk_speed": float(max(h["speed"] for h in history)),
        "optimizer_s": ask_s, "wall_s": time.monotonic() - started,
    }


def _run_task(task: tuple[str, int, str, str, dict | None, int]) -> dict[str, Any]:
    method, seed, rig, morph, prior, budget = task
    with threadpool_limits(1):  # one BLAS thread per worker: the workers are the parallelism
        return run(method, seed, rig, morph, None if prior is None else Prior.from_json(prior), budget)


# -- the report ------------------------------------------------------------------------------
def at(curve: list[dict[str, Any]], trials: int, key: str = "speed") -> float:
    """The value at the last batch boundary at or before ``trials`` (NaN before the first)."""
    v = [c[key] for c in curve if c["trials"] <= trials]
    return float(v[-1]) if v else math.nan


def trials_to(curve: list[dict[str, Any]], target: float) -> float:
    """Trials at the first batch boundary whose claimed best re-walks at >= target (inf: never)."""
    return next((float(c["trials"]) for c in curve if c["speed"] >= target), math.inf)


def report(results: dict[str, dict[str, Any]], out: Path, img: Path) -> str:
    runs_by: dict[str, list[dict[str, Any]]] = {}
    for r in results.values():
        runs_by.setdefault(r["method"], []).append(r)
    methods = [m for m in METHODS if m in runs_by]
    best = max(at(r["curve"], BUDGET) for rs in runs_by.values() for r in rs)
    target = TARGET_FRACTION * best
    lines = [
        f"Target: {TARGET_FRACTION:.0%} of the best re-walked speed any run's claimed best had at {BUDGET} trials "
        f"({best:.3f} m/s): {target:.3f} m/s.",
        "",
        "| method | seeds | " + " | ".join(f"@{c}" for c in CHECKPOINTS) + " | trials to 95 % (median; each seed) | claimed vs re-walked fitness @400 "
        "| invalid trials | optimizer s / run |",
        "|---" * (len(CHECKPOINTS) + 6) + "|",
    ]
    curves = {}
    for method in methods:
        rs = sorted(runs_by[method], key=lambda r: r["seed"])
        cells = []
        for c in CHECKPOINTS:
            v = np.array([at(r["curve"], c) for r in rs])
            v = v[np.isfinite(v)]
            cells.append("-" if v.size == 0 else f"{np.median(v):.3f}" + (f" ({v.min():.2f}-{v.max():.2f})" if v.size > 1 else ""))
        hits = [trials_to(r["curve"], target) for r in rs]
        each = ", ".join("-" if math.isinf(h) else f"{h:.0f}" for h in hits)
        median = float(np.median(hits))
        extra = f" (+{RECORD_GAITS + RECORD_REWALK} recording)" if METHODS[method][2] == "fitted" else ""
        gaps = [abs(c["claimed_fitness"] - c["fitness"]) / abs(c["fitness"]) for c in (r["curve"][-1] for r in rs)]
        invalid = sum(r["invalid"] for r in rs) / sum(r["trials"] for r in rs)
        lines.append(
            f"| {method} | {len(rs)} | " + " | ".join(cells)
            + f" | {f'>{BUDGET}' if math.isinf(median) else f'{median:.0f}'}{extra} ({each}) | {np.median(gaps):.0%} (max {max(gaps):.0%}) "
            + f"| {invalid:.1%} | {np.mean([r['optimizer_s'] for r in rs]):.0f} |"
        )
        n = np.arange(max(r["curve"][0]["trials"] for r in rs), BUDGET + 1)
        per_seed = np.array([[at(r["curve"], k) for k in n] for r in rs])
        curves[method] = (n, np.nanmean(per_seed, axis=0), np.nanstd(per_seed, axis=0))
    first = next(iter(results.values()))
    title = f"claimed best, re-walked {REWALKS} times on the {first['rig']} reality rig ({first['morphology']})"
    sample_efficiency_plot(curves, img, title, ylabel="rig speed of the claimed best (m/s)", target=target, xlabel="rig trials")
    text = "\n".join(lines)
    (out / "rig_efficiency.md").write_text(text + "\n")
    return text


def save(results: dict[str, dict[str, Any]], path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=0) + "\n")
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--rig", default="soft")
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget", type=int, default=BUDGET, help="rig trials per run (the report's checkpoints assume 400)")
    ap.add_argument("--out", type=Path, default=RESULTS / "rig_efficiency")
    ap.add_argument("--img", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "img" / "rig_efficiency.png")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "runs.json"
    results: dict[str, dict[str, Any]] = json.loads(path.read_text()) if path.exists() else {}
    if not args.report_only:
        methods = [m.strip() for m in args.methods.split(",")]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise SystemExit(f"unknown method(s) {', '.join(unknown)}: choose from {', '.join(METHODS)}")
        priors: dict[str, dict] = {}
        for name in {METHODS[m][2] for m in methods} - {None}:
            physics = fitted_twin(args.rig, args.morphology, args.out, args.workers) if name == "fitted" else TwinPhysics()
            priors[str(name)] = prior_for(str(name), physics, args.morphology, args.out, args.workers).to_json()
        tasks = [
            (m, s, args.rig, args.morphology, priors.get(str(METHODS[m][2])), args.budget)
            for s in args.seeds for m in methods if f"{m}/{s}" not in results
        ]
        print(f"{len(tasks)} runs of {args.budget} rig trials ({len(results)} already done)", flush=True)
        with ProcessPoolExecutor(args.workers) as pool:
            futures = {pool.submit(_run_task, t): t for t in tasks}
            for f in as_completed(futures):
                r = f.result()
                results[f"{r['method']}/{r['seed']}"] = r
                save(results, path)
                print(f"{r['method']} seed {r['seed']}: {at(r['curve'], args.budget):.3f} m/s at {r['trials']}, {r['wall_s'] / 60:.1f} min", flush=True)
    print(report(results, args.out, args.img))


if __name__ == "__main__":
    main()
