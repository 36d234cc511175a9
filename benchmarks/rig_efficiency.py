"""Few-trial optimization on a rig that is not the twin (docs/benchmarks.md, "Few-trial optimization on a rig that is
not the twin" and "The first half hour (issue 22 item 4)").

The "rig" is a reality rig walked on the fast reality path (``LoggedReality``:
its physics without pty, bus or wall clock): ``--rig outside`` (the default) is
``examples/reality/outside.toml`` (MuJoCo, outside the twin's model class,
docs/twin.md "The outside rig"), ``--rig soft`` the ax18 law with other
constants, masses and friction (``examples/reality/soft.toml``); both draw
ground friction, hub drag and servo warmth (the outside rig also battery and
heat) per trial. Every method gets ``--budget`` rig trials (default 100):

* ``bo+ensemble``: BO whose prior is the K = 5 twin ensemble fitted (``twin fit
  --ensemble 5``, 60 evaluations) to 50 logged trials of this rig (the ``twin
  record`` design: 40 Latin-hypercube gaits, the 10 fastest walked again): the
  members' mean fitness, their std the prior's uncertainty (``Prior.std``).
  ``bo+fitted``: the ensemble's centre, the fitted twin alone (``--fitted FILE``
  another twin file). The 50 recording trials are rig time too: the table adds
  them. The ensemble is made once per rig and morphology and saved as
  ``ensemble-RIG-MORPH.toml`` in --out (the outside rig's active ensemble there
  is the one ``benchmarks/transfer.py --ensemble`` fitted, its members copied
  from ``results/transfer-ensemble.json``).
* ``bo+default``: BO whose prior is the default (stiff-servo) twin.
* ``bo``: BO without a prior (a Latin hypercube initial design).
* ``ga16``, ``cmaes`` (pycma's default population), ``random`` (pop 16),
  ``optuna-tpe`` (batch 4) and ``optuna-cmaes``: Optuna as it ships.

BO asks batches of 4 and learns the prior's weight (``y = a prior + b + GP``; by the walked points' leave-one-out
likelihood, ``loo_weight``, recorded per run;
``--full-weight``: the prior at weight 1, the optimizer before issue 22). A prior
is ``--candidates`` Latin-hypercube genomes (400; a session's default is 2,000)
walked on the prior's twin before any run, the same set for every seed and
rig; each member of an ensemble walks the set once and is saved
(``prior-LABEL-MORPH-N.json``): the fitted twin's prior is member 1's.

**What each method claims.** At every batch boundary each method names its
best gait: BO the observed genome with the best GP posterior mean
(``BayesOpt.best``); the others the genome with the best mean fitness over
its walks so far. The claim's **rig speed** is the mean of ``--rewalks`` (3)
fresh re-walks on the rig, trial numbers of their own, the same for every gait
(common random numbers), cached per genome across runs
(``rewalks-RIG-MORPH.json``), so a claim that does not change is not walked
again. **The best known gait**: the 5 claims of any run with the best re-walked
speed are walked 10 more times (the same trial numbers for each); the best of
their 13-walk means is the denominator of "95 %".

**Invalid trials.** The fast path has no bus, battery or thermal model, so the
only invalid trial it can show is one the rig's stall watch
(``robot.safety.blocked_joints``, the rule the driver applies) would have
stopped: a servo at its torque limit without moving for 1.5 s. Such a trial is
checked from its tick log after the walk, costs its trial, and its genome is
told as failed (NaN for an optimizer that accepts infeasible genomes, else the
standing score the session tells).

Results go to --out (one JSON entry per method x seed, saved after every run,
so an interrupted grid or a later ``--methods`` call adds to it); the report is
Markdown tables (``--report-only`` re-makes them from the saved runs) and a plot
in docs/img/.

    nice -n 10 .venv/bin/python benchmarks/rig_efficiency.py --rig outside --morphology active --seeds 1 2 3
    nice -n 10 .venv/bin/python benchmarks/rig_efficiency.py --rig outside --morphology static --seeds 1 2 3
    .venv/bin/python benchmarks/rig_efficiency.py --rig outside --morphology active --report-only

The 400-trial table on the soft rig (before issue 22: ``results/rig_efficiency/runs.json``):

    .venv/bin/python benchmarks/rig_efficiency.py --rig soft --budget 400 --seeds 1 2 3 4 5 --candidates 2000 --rewalks 5 \\
        --full-weight --fitted benchmarks/results/rig_efficiency/fitted-soft-active.toml \\
        --methods bo+fitted,bo+default,bo,ga16,cmaes,random,optuna-tpe,optuna-cmaes
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits
from twin_fit import REALITY_FILES, reality

from hilgait.gait.genome import genome_length
from hilgait.morphology import AX18_STALL_TORQUE_NM, morphology
from hilgait.optimizer import Prior, make_optimizer
from hilgait.optimizer.bo import BayesOpt
from hilgait.optimizer.design import latin_hypercube
from hilgait.robot.safety import SafetyPolicy, StallWatch, Telemetry, blocked_joints
from hilgait.sim_twin.evaluate import RealityEvaluator
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit
from hilgait.sim_twin.outside.spec import OutsidePhysics, load_outside
from hilgait.sim_twin.physics import TwinPhysics, load_physics, physics_setting, save_physics
from hilgait.trial.log import TrialRecord
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import standing_result
from hilgait.trials.app.plots import sample_efficiency_plot
from hilgait.trials.app.prior import twin_prior
from hilgait.trials.session.settings import SessionSettings

# method -> (optimizer kind, pop (None: the optimizer's default), prior twin)
METHODS: dict[str, tuple[str, int | None, str | None]] = {
    "bo+ensemble": ("bo", 4, "ensemble"),
    "bo+fitted": ("bo", 4, "fitted"),
    "bo+default": ("bo", 4, "default"),
    "bo": ("bo", 4, None),
    "ga16": ("ga", 16, None),
    "cmaes": ("cmaes", None, None),
    "random": ("random", 16, None),
    "optuna-tpe": ("optuna-tpe", 4, None),
    "optuna-cmaes": ("optuna-cmaes", None, None),
}
FIRST_HALF_HOUR = ("bo+ensemble", "bo+fitted", "bo+default", "bo", "ga16", "cmaes", "optuna-tpe")  # the default --methods
CHECKPOINTS = (10, 15, 20, 30, 50, 100, 200, 400)
LEGACY_CHECKPOINTS = (10, 20, 30, 50, 100, 200, 400)  # the 400-trial table's columns
BUDGET = 100
REWALKS = 3
CONFIRM_TOP, CONFIRM_WALKS = 5, 10  # the best known gait: the top claims walked this many times more
REWALK_TRIAL0 = 900_000_001  # the re-walks' trial numbers: apart from every run's (seed * 100,000 + k) and the recording's
RECORD_TRIAL0 = 800_000_001
PRIOR_SEED = 7  # the candidate set's seed (SessionSettings.seed for twin_prior)
RECORD_GAITS, RECORD_REWALK, RECORD_SEED = 40, 10, 1
TARGET_FRACTION = 0.95
RESULTS = Path(__file__).parent / "results"
Rig = TwinPhysics | OutsidePhysics


def rig_physics(name: str) -> Rig:
    """``examples/reality/NAME.toml``: an outside rig (``outside*``, MuJoCo) or a reality file of the twin's own equations."""
    return load_outside(REALITY_FILES / f"{name}.toml") if name.startswith("outside") else reality(name)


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
def record(rig: str, morph: str) -> list[TrialRecord]:
    """The ``twin record`` design on the rig: 40 LHS genomes, then the 10 fastest again (trials from ``RECORD_TRIAL0``)."""
    genomes = latin_hypercube(RECORD_GAITS, genome_length(morphology(morph)), np.random.default_rng(RECORD_SEED))
    walker = LoggedReality(morph, TrialConfig(), rig_physics(rig), RECORD_TRIAL0)  # type: ignore[arg-type]  # either kind walks
    try:
        logs = [walker.walk(g).log for g in genomes]
        fastest = np.argsort([-r.measured_speed for r in logs])[:RECORD_REWALK]  # type: ignore[union-attr]
        logs += [walker.walk(genomes[i]).log for i in fastest]
    finally:
        walker.close()
    return logs  # type: ignore[return-value]


def ensemble_twin(rig: str, morph: str, out: Path, workers: int, members: int, evaluations: int) -> TwinPhysics:
    """The K-member ensemble fitted on 50 logged trials of the rig; member 1 (its centre) is the fit (cached in ``out``)."""
    path = out / f"ensemble-{rig}-{morph}.toml"
    if path.exists():
        return load_physics(path)
    t = time.process_time()
    logs = record(rig, morph)
    report = fit(logs, [f"{rig}/{morph}/{i}" for i in range(len(logs))], FitSpec(workers=workers, seed=1, ensemble=members, evaluations=evaluations))
    save_physics(report.physics, path)
    print(f"fitted ensemble: {len(logs)} rig trials, {(time.process_time() - t) / 60:.1f} CPU-min here (+ the fit's workers) -> {path}", flush=True)
    return report.physics


def twin_prior_for(physics: TwinPhysics, label: str, morph: str, candidates: int, out: Path, workers: int) -> Prior:
    """One twin's fitness over the candidate set (cached as ``prior-LABEL-MORPH-N.json`` in ``out``)."""
    path = out / f"prior-{label}-{morph}-{candidates}.json"
    if path.exists():
        return Prior.from_json(json.loads(path.read_text()))
    t = time.monotonic()
    setting = {} if physics == TwinPhysics() else physics_setting(physics)
    settings = SessionSettings(morphology=morph, optimizer="bo", prior="twin", seed=PRIOR_SEED, prior_candidates=candidates, twin_physics=setting)
    prior = twin_prior(settings, workers=workers, show=False)
    path.write_text(json.dumps(prior.to_json()))
    print(f"prior {label}: {len(prior)} candidates on the twin, {(time.monotonic() - t) / 60:.1f} min", flush=True)
    return prior


def priors_for(names: set[str], rig: str, morph: str, args: argparse.Namespace) -> dict[str, Prior]:
    """The priors the methods need: the default twin's, the fitted twin's, the fitted ensemble's (members' mean and std)."""
    out, workers = args.out, args.workers
    priors: dict[str, Prior] = {}
    if "default" in names:
        priors["default"] = twin_prior_for(TwinPhysics(), "default", morph, args.candidates, out, workers)
    if names & {"fitted", "ensemble"}:
        if args.fitted is not None and "ensemble" not in names:
            ens = None
        else:
            ens = ensemble_twin(rig, morph, out, workers, args.members, args.evaluations)
        walked = ens.members() if "ensemble" in names else () if ens is None else ens.members()[:1]  # bo+fitted alone: member 1's
        per = [twin_prior_for(m, f"{rig}-member{k}", morph, args.candidates, out, workers) for k, m in enumerate(walked, 1)]
        if "fitted" in names and args.fitted is not None:
            priors["fitted"] = twin_prior_for(load_physics(args.fitted), args.fitted.stem, morph, args.candidates, out, workers)
        elif "fitted" in names:
            priors["fitted"] = per[0]
        if "ensemble" in names:
            f = np.array([p.mean for p in per])
            assert all(np.array_equal(p.genomes, per[0].genomes) for p in per)
            priors["ensemble"] = Prior(per[0].genomes, f.mean(axis=0), f"twin ensemble of {len(per)}, {rig}, {morph}", f.std(axis=0))
    return priors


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


def rewalked(checker: RealityEvaluator, genome: np.ndarray, walks: int, known: dict[str, dict[str, list[float]]]) -> dict[str, list[float]]:
    """The gait's first ``walks`` re-walks (trials ``REWALK_TRIAL0 + k``), walking only those ``known`` does not hold yet."""
    entry = known.setdefault(json.dumps(genome.tolist()), {"speeds": [], "fitnesses": []})
    for k in range(len(entry["speeds"]), walks):
        r = checker(genome, REWALK_TRIAL0 + k)
        entry["speeds"].append(float(r.speed))
        entry["fitnesses"].append(float(r.fitness))
    return {"speeds": entry["speeds"][:walks], "fitnesses": entry["fitnesses"][:walks]}


def run(
    method: str, seed: int, rig: str, morph: str, prior: Prior | None, budget: int = BUDGET, walks: int = REWALKS,
    known: dict[str, dict[str, list[float]]] | None = None, learn_weight: bool = True, initial: int | None = None,
) -> dict[str, Any]:
    """One method, one seed: ``budget`` rig trials, the claimed best re-walked at every batch boundary; the re-walks it
    made are returned under ``"rewalks"`` (``known``: re-walks already made, not repeated; ``initial``: bo without a
    prior's design size, None for BayesOpt's default)."""
    kind, pop, _ = METHODS[method]
    m = morphology(morph)
    dim = genome_length(m)
    pop = pop or 4 + int(3 * math.log(dim))
    config = TrialConfig()
    physics = rig_physics(rig)
    if kind == "bo":
        opt: Any = BayesOpt(
            dim, np.random.default_rng(seed), pop=pop, budget=budget, prior=prior, learn_weight=learn_weight,
            initial=initial if prior is None else None,
        )
    else:
        opt = make_optimizer(kind, dim, seed, pop, math.ceil(budget / pop))
    walker = LoggedReality(morph, config, physics, first_trial=seed * 100_000 + 1)  # type: ignore[arg-type]  # either kind walks
    checker = RealityEvaluator(morph, config, physics)
    known = {} if known is None else known
    before = set(known)
    history: list[dict[str, Any]] = []
    curve: list[dict[str, Any]] = []
    ask_s = 0.0
    started, cpu, load = time.monotonic(), time.process_time(), os.getloadavg()[0]
    try:
        while len(history) < budget:
            t = time.process_time()
            x = opt.ask()
            ask_s += time.process_time() - t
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
                t = time.process_time()
                opt.tell(x, told)
                ask_s += time.process_time() - t
            genome, estimate = claimed_best(opt, history)
            w = rewalked(checker, genome, walks, known)
            v = np.array(w["speeds"])
            point = {"trials": len(history), "claimed_fitness": estimate, "speed": float(v.mean()), "speed_std": float(v.std(ddof=1)),
                     "fitness": float(np.mean(w["fitnesses"])), "genome": genome.tolist()}
            if kind == "bo" and prior is not None:
                point |= {"weight": opt.prior_weight, "rho": opt.prior_rank_correlation()}
            curve.append(point)
    finally:
        walker.close()
        checker.close()
    return {
        "method": method, "seed": seed, "rig": rig, "morphology": morph, "pop": pop, "curve": curve, "budget": budget,
        "invalid": int(sum(h["invalid"] for h in history)), "trials": len(history), "learn_weight": learn_weight,
        "initial": int(opt.initial) if kind == "bo" else None,
        "fresh_with_prior": bool(kind == "bo" and prior is not None and opt.fresh_with_prior),
        "loo_weight": bool(kind == "bo" and prior is not None and opt.loo_weight),
        "best_single_walk_speed": float(max(h["speed"] for h in history)),
        "optimizer_s": ask_s, "wall_s": time.monotonic() - started, "cpu_s": time.process_time() - cpu,
        "load": [load, os.getloadavg()[0]], "rewalks": {k: v for k, v in known.items() if k not in before},
    }


def _run_task(task: tuple[str, int, str, str, dict | None, int, int, dict, bool, int | None]) -> dict[str, Any]:
    method, seed, rig, morph, prior, budget, walks, known, learn, initial = task
    with threadpool_limits(1):  # one BLAS thread per worker: the workers are the parallelism
        return run(method, seed, rig, morph, None if prior is None else Prior.from_json(prior), budget, walks, known, learn, initial)


def confirm(results: dict[str, dict[str, Any]], rig: str, morph: str, known: dict[str, dict[str, list[float]]], walks: int) -> None:
    """The ``CONFIRM_TOP`` best re-walked claims of any run walked ``CONFIRM_WALKS`` more times (into ``known``)."""
    top = top_claims(results, known, walks)
    checker = RealityEvaluator(morph, TrialConfig(), rig_physics(rig))
    try:
        with threadpool_limits(1):
            for key in top:
                rewalked(checker, np.array(json.loads(key)), walks + CONFIRM_WALKS, known)
    finally:
        checker.close()


def top_claims(results: dict[str, dict[str, Any]], known: dict[str, dict[str, list[float]]], walks: int) -> list[str]:
    claims = {json.dumps(c["genome"]) for r in results.values() for c in r["curve"]}
    return sorted(claims, key=lambda k: -float(np.mean(known[k]["speeds"][:walks])))[:CONFIRM_TOP]


# -- the report ------------------------------------------------------------------------------
def at(curve: list[dict[str, Any]], trials: int, key: str = "speed") -> float:
    """The value at the last batch boundary at or before ``trials`` (NaN before the first)."""
    v = [c[key] for c in curve if c["trials"] <= trials]
    return float(v[-1]) if v and v[-1] is not None else math.nan


def trials_to(curve: list[dict[str, Any]], target: float) -> float:
    """Trials at the first batch boundary whose claimed best re-walks at >= target (inf: never)."""
    return next((float(c["trials"]) for c in curve if c["speed"] >= target), math.inf)


def best_known(results: dict[str, dict[str, Any]], known: dict[str, dict[str, list[float]]], walks: int, budget: int) -> tuple[float, str]:
    """The best known gait's speed and how it was measured: the best mean over the confirming walks of any claim confirmed
    (each grid confirms its top claims, so a gait confirmed once stays known when later runs push it out of the top),
    else (runs made before the confirmation) the best re-walked claim any run had at the end."""
    claims = {json.dumps(c["genome"]) for r in results.values() for c in r["curve"]}
    confirmed = [k for k in claims if len(known.get(k, {}).get("speeds", [])) >= walks + CONFIRM_WALKS]
    if confirmed:
        best = max(float(np.mean(known[k]["speeds"][: walks + CONFIRM_WALKS])) for k in confirmed)
        return best, f"the best of the {len(confirmed)} confirmed claims' means over {walks + CONFIRM_WALKS} walks"
    return max(at(r["curve"], budget) for r in results.values()), f"the best re-walked speed any run's claimed best had at {budget} trials"


def bootstrap_diff(a: np.ndarray, b: np.ndarray, n: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """mean(a) - mean(b) and its bootstrap 95 % interval (the seeds of each resampled with replacement, independently)."""
    rng = np.random.default_rng(seed)
    d = rng.choice(a, (n, len(a))).mean(axis=1) - rng.choice(b, (n, len(b))).mean(axis=1)
    return float(a.mean() - b.mean()), float(np.percentile(d, 2.5)), float(np.percentile(d, 97.5))


def report(
    results: dict[str, dict[str, Any]], out: Path, img: Path, known: dict[str, dict[str, list[float]]], walks: int,
    others: dict[str, dict[str, Any]] | None = None,
) -> str:
    """The tables of ``results``; the best known gait (the target) from their claims and ``others``' (earlier runs of the rig)."""
    runs_by: dict[str, list[dict[str, Any]]] = {}
    for r in results.values():
        runs_by.setdefault(r["method"], []).append(r)
    methods = [m for m in METHODS if m in runs_by]
    first = next(iter(results.values()))
    budget = int(first.get("budget", 400))
    marks = [c for c in (LEGACY_CHECKPOINTS if budget == 400 else CHECKPOINTS) if c <= budget]
    best, how = best_known({**(others or {}), **results}, known, walks, budget)
    target = TARGET_FRACTION * best
    lines = [
        f"Target: {TARGET_FRACTION:.0%} of the best known gait ({how}: {best:.3f} m/s): {target:.3f} m/s.",
        "",
        "| method | seeds | " + " | ".join(f"@{c}" for c in marks) + " | trials to 95 % (median; each seed) | prior's weight a (each seed) "
        f"| claimed vs re-walked fitness @{budget} | invalid trials | CPU s / run |",
        "|---" * (len(marks) + 7) + "|",
    ]
    curves = {}
    for method in methods:
        rs = sorted(runs_by[method], key=lambda r: r["seed"])
        cells = []
        for c in marks:
            v = np.array([at(r["curve"], c) for r in rs])
            v = v[np.isfinite(v)]
            cells.append("-" if v.size == 0 else f"{np.median(v):.3f}" + (f" ({v.min():.2f}-{v.max():.2f})" if v.size > 1 else ""))
        hits = [trials_to(r["curve"], target) for r in rs]
        each = ", ".join("-" if math.isinf(h) else f"{h:.0f}" for h in hits)
        median = float(np.median(hits))
        extra = f" (+{RECORD_GAITS + RECORD_REWALK} recording)" if METHODS[method][2] in ("fitted", "ensemble") else ""
        weights = ", ".join(f"{r['curve'][-1]['weight']:.2f}" for r in rs) if "weight" in rs[0]["curve"][-1] else "-"
        gaps = [abs(c["claimed_fitness"] - c["fitness"]) / abs(c["fitness"]) for c in (r["curve"][-1] for r in rs)]
        invalid = sum(r["invalid"] for r in rs) / sum(r["trials"] for r in rs)
        cost = np.mean([r.get("cpu_s", r["wall_s"]) for r in rs])
        lines.append(
            f"| {method} | {len(rs)} | " + " | ".join(cells)
            + f" | {f'>{budget}' if math.isinf(median) else f'{median:.0f}'}{extra}; each: {each} | {weights} | {np.median(gaps):.0%} (max {max(gaps):.0%}) "
            + f"| {invalid:.1%} | {cost:.0f} |"
        )
        n = np.arange(max(r["curve"][0]["trials"] for r in rs), budget + 1)
        per_seed = np.array([[at(r["curve"], k) for k in n] for r in rs])
        curves[method] = (n, np.nanmean(per_seed, axis=0), np.nanstd(per_seed, axis=0))
    if "bo" in runs_by and len(runs_by["bo"]) > 1:
        lines += ["", "A prior against none: mean re-walked speed minus bo's without a prior (m/s), bootstrap 95 % interval over the seeds "
                  "(**bold**: worse than none by more than noise, the interval below 0):", "",
                  "| prior | " + " | ".join(f"@{c}" for c in marks) + " |", "|---" * (len(marks) + 1) + "|"]
        none = {c: np.array([at(r["curve"], c) for r in runs_by["bo"]]) for c in marks}
        for method in (m for m in methods if METHODS[m][0] == "bo" and METHODS[m][2] is not None):
            cells = []
            for c in marks:
                d, lo, hi = bootstrap_diff(np.array([at(r["curve"], c) for r in runs_by[method]]), none[c])
                cell = f"{d:+.3f} [{lo:+.2f}, {hi:+.2f}]"
                cells.append(f"**{cell}**" if hi < 0 else cell)
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
    title = f"claimed best, re-walked {walks} times on the {first['rig']} reality rig ({first['morphology']})"
    sample_efficiency_plot(curves, img, title, ylabel="rig speed of the claimed best (m/s)", target=target, xlabel="rig trials")
    text = "\n".join(lines)
    (out / f"{img.stem}.md").write_text(text + "\n")
    return text


def save(results: dict[str, Any], path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=0) + "\n")
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default=",".join(FIRST_HALF_HOUR))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--rig", default="outside", help="examples/reality/RIG.toml: outside (MuJoCo), soft, ...")
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget", type=int, default=BUDGET, help="rig trials per run (400: the old table's columns)")
    ap.add_argument("--rewalks", type=int, default=REWALKS, help="re-walks of each claim")
    ap.add_argument("--candidates", type=int, default=400, help="the prior's candidate set (a session's default: 2000)")
    ap.add_argument("--members", type=int, default=5, help="the fitted ensemble's K")
    ap.add_argument("--evaluations", type=int, default=60, help="twin fit's evaluations for the ensemble")
    ap.add_argument("--fitted", type=Path, default=None, help="bo+fitted's twin file (default: the fitted ensemble's centre)")
    ap.add_argument("--full-weight", action="store_true", help="bo with the prior at weight 1 (learn_weight=False: before issue 22)")
    ap.add_argument("--tag", default="", help="appended to the runs' file and plot names (e.g. fresh: bo after its fresh candidates)")
    ap.add_argument("--best-of", type=Path, nargs="*", default=[], help="earlier runs files of this rig: their claims join the best known gait")
    ap.add_argument("--out", type=Path, default=RESULTS / "rig_efficiency")
    ap.add_argument("--img", type=Path, default=None, help="default docs/img/rig_efficiency-RIG-MORPH-BUDGET.png")
    ap.add_argument("--bo-initial", type=int, default=None, help="bo without a prior's initial design (default: BayesOpt's, 2 dim in whole batches)")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    legacy = (args.rig, args.morphology, args.budget, args.full_weight) == ("soft", "active", 400, True)
    tag = f"{'-full' if args.full_weight else ''}{f'-{args.tag}' if args.tag else ''}"
    stem = "rig_efficiency" if legacy else f"rig_efficiency-{args.rig}-{args.morphology}-{args.budget}{tag}"
    img = args.img or Path(__file__).resolve().parents[1] / "docs" / "img" / f"{stem}.png"
    path = args.out / ("runs.json" if legacy else f"runs-{args.rig}-{args.morphology}-{args.budget}{tag}.json")
    cache_path = args.out / f"rewalks-{args.rig}-{args.morphology}.json"
    results: dict[str, dict[str, Any]] = json.loads(path.read_text()) if path.exists() else {}
    known: dict[str, dict[str, list[float]]] = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    others = {f"{p.name}:{k}": v for p in args.best_of for k, v in json.loads(p.read_text()).items()}
    if not args.report_only:
        methods = [m.strip() for m in args.methods.split(",")]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise SystemExit(f"unknown method(s) {', '.join(unknown)}: choose from {', '.join(METHODS)}")
        priors = {k: p.to_json() for k, p in priors_for({str(METHODS[m][2]) for m in methods} - {"None"}, args.rig, args.morphology, args).items()}
        tasks = [(m, s) for s in args.seeds for m in methods if f"{m}/{s}" not in results]
        print(f"{len(tasks)} runs of {args.budget} rig trials ({len(results)} already done), load {os.getloadavg()[0]:.1f}", flush=True)
        with ProcessPoolExecutor(args.workers) as pool:
            running: dict[Future, tuple[str, int]] = {}
            while tasks or running:
                while tasks and len(running) < args.workers:  # submitted one by one: each run starts with the re-walks made so far
                    m, s = tasks.pop(0)
                    task = (
                        m, s, args.rig, args.morphology, priors.get(str(METHODS[m][2])), args.budget, args.rewalks, known,
                        not args.full_weight, args.bo_initial,
                    )
                    running[pool.submit(_run_task, task)] = (m, s)
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    del running[f]
                    r = f.result()
                    for k, v in r.pop("rewalks").items():
                        if len(v["speeds"]) > len(known.get(k, {}).get("speeds", [])):
                            known[k] = v
                    results[f"{r['method']}/{r['seed']}"] = r
                    save(known, cache_path)
                    save(results, path)
                    print(f"{r['method']} seed {r['seed']}: {at(r['curve'], args.budget):.3f} m/s at {r['trials']}, "
                          f"{r['cpu_s']:.0f} s CPU, {r['wall_s'] / 60:.1f} min, load {r['load'][0]:.1f}-{r['load'][1]:.1f}", flush=True)
        t = time.process_time()
        confirm({**others, **results}, args.rig, args.morphology, known, args.rewalks)
        save(known, cache_path)
        print(f"best known confirmed: {time.process_time() - t:.0f} s CPU", flush=True)
    print(report(results, args.out, img, known, args.rewalks, others))


if __name__ == "__main__":
    main()
