"""The study on a fitted twin (docs/benchmarks.md, "Twin identification"): does the morphology ordering change?

One reality rig (``examples/reality/<rig>.toml``, default ``soft``: the rig the
default twin gets most wrong). Per morphology, the twin is fitted to 50 logged
trials of that rig (``twin_fit.record``: 40 Latin-hypercube gaits + the 10
fastest again; ``hilgait.sim_twin.fit.fit``, the ax18 law's default subset), as
``benchmarks/twin_fit.py`` does, so the fitted twins are the ones in its table.
The fitted constants are the rig's servo, friction and mass, but each fit saw
one morphology's logs only, so every morphology gets its own fitted twin and
its own study (``run_study(..., twin=<its file>)``, the code of ``hilgait
study``).

Then the reduced-budget study (the paper's GA, mutation p in {0.3, 0.5, 0.7} x
``--seeds``, ``--pop`` x ``--gens``) runs three times with the same seeds: on
the default twin, on each morphology's fitted twin, and on the reality rig
itself (``--twin examples/reality/<rig>.toml``: a twin session on the reality
physics, every trial its own draw of friction and servo warmth, numbered by
journal attempt). Every run's best gait (by the journal's fitness) is then
walked once on the default twin and on its morphology's fitted twin
(deterministic) and ``--walks`` times on the reality rig (``RealityEvaluator``,
fresh trial numbers, the same ones for every gait: common random numbers).

    nice .venv/bin/python benchmarks/twin_study.py                    # soft, pop 16 x 10 gens, seed 1: ~20 min on one core
    nice .venv/bin/python benchmarks/twin_study.py --no-reality-study  # skip the evolution on the rig itself
    nice .venv/bin/python benchmarks/twin_study.py --rig heavy --work /tmp/twin_study_heavy

Run folders, fitted twin files and fit summaries go to ``--work`` (default
/tmp/twin_study-<rig>); running the same command again resumes the studies and
reuses the fits. Prints a Markdown table and writes benchmarks/results/twin_study.json.

``--outside`` (issue 19, fourth pass: docs/benchmarks.md "The outside rig, fourth pass"): the same reduced study on the
outside rig (``examples/reality/outside.toml``, MuJoCo), each morphology on its own fitted ensemble (``--ensembles``: the
files ``twin fit LOGS --ensemble 5 --evaluations 60`` wrote from that morphology's 50 logged trials), on its fit alone
(the ensemble's member 1) and on the default twin; every run's best walked ``--walks`` times on the rig (trials
910 001 on, the same for every gait). Saved after every study to ``benchmarks/results/twin_study-outside.json``.

    nice -n 10 .venv/bin/python benchmarks/twin_study.py --outside --morphologies active,static --walks 3 --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from twin_fit import REALITY_FILES, reality, record

from hilgait.sim_twin.evaluate import RealityEvaluator, TwinEvaluator
from hilgait.sim_twin.fit import FitSpec, fit, physics_value
from hilgait.sim_twin.physics import TwinPhysics, load_physics, save_physics
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.study import MUTATIONS, run_folder, run_study
from hilgait.trials.session.journal import Journal

MORPHS = ("nofoot", "static", "active")
STUDIES = ("default", "fitted", "reality")  # the physics each study evolved on
REWALK_TRIAL = 1_000_000  # re-walk k of every gait is reality trial REWALK_TRIAL + k (none of them logged or evolved on)
PAPER_ROBOT = {"static": 0.24, "active": 0.08, "nofoot": 0.03}  # m/s, the paper's robot


def fitted_twin(rig: str, morph: str, args: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """The twin fitted to 50 logged trials of ``rig`` walking ``morph`` (cached in --work), and the fit's summary."""
    path, summary_path = args.work / "twins" / f"{rig}-{morph}.toml", args.work / "twins" / f"{rig}-{morph}.json"
    if path.exists() and summary_path.exists():
        return path, json.loads(summary_path.read_text())
    t = time.monotonic()
    logs = record(rig, morph, args.gaits, args.rewalk, args.seed, TrialConfig())
    walk_s = time.monotonic() - t
    spec = FitSpec(servo="ax18", evaluations=args.evaluations, periods=args.periods, workers=1, seed=args.seed)
    report = fit(logs, [f"{rig}/{morph}/{i}" for i in range(len(logs))], spec)
    law = report.laws[0]
    keep = ("median_abs_speed_error_m_s", "median_rel_speed_error_fast", "fast_gaits", "spearman", "joint_rms_deg")
    summary = {
        "trials": len(logs), "walk_s": walk_s, "fit_s": report.wall_time_s, "evaluations": law.evaluations, "periods": spec.periods,
        "default": {k: report.default[k] for k in keep}, "fitted": {k: law.validation[k] for k in keep},
        "params": {k: physics_value(law.physics, k) for k in law.params},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    save_physics(report.physics, path)
    summary_path.write_text(json.dumps(summary, indent=1, default=float) + "\n")
    return path, summary


def run_bests(out: Path, morph: str, seeds: list[int]) -> list[dict[str, Any]]:
    """Each run's best trial (the journal's highest fitness): mutation, seed, genome, fitness, speed."""
    bests = []
    for p in MUTATIONS:
        for s in seeds:
            with Journal.open(run_folder(out, morph, p, s)) as journal:
                b = journal.best()
            assert b is not None, f"{run_folder(out, morph, p, s)}: no valid trial"
            bests.append({"mutation": p, "seed": s, "genome": b["genome"], "fitness": b["fitness"], "speed": b["speed"]})
    return bests


def rewalk(morph: str, genome: list[float], physics: dict[str, TwinPhysics], walks: int) -> dict[str, Any]:
    """The gait once on the default and the fitted twin, ``walks`` times on the reality rig (trials REWALK_TRIAL + 1, ...)."""
    g = np.asarray(genome, dtype=float)
    out: dict[str, Any] = {}
    for name in ("default", "fitted"):
        ev = TwinEvaluator(morph, TrialConfig(), physics=physics[name])
        try:
            out[f"{name}_twin_speed"] = ev(g).speed
        finally:
            ev.close()
    rig = RealityEvaluator(morph, TrialConfig(), physics["reality"])
    try:
        speeds = [rig(g, REWALK_TRIAL + k).speed for k in range(1, walks + 1)]
    finally:
        rig.close()
    out["reality_speeds"] = speeds
    out["reality_mean"], out["reality_std"] = float(np.mean(speeds)), float(np.std(speeds, ddof=1)) if walks > 1 else 0.0
    return out


OUTSIDE_REWALK_TRIAL = 910_000  # --outside: re-walk k of every gait is outside-rig trial OUTSIDE_REWALK_TRIAL + k
ENSEMBLES = Path(__file__).parent / "results" / "rig_efficiency" / "ensemble-outside-{}.toml"


def outside_main(args: argparse.Namespace, morphs: list[str], seeds: list[int]) -> None:
    """The study on the outside rig: each morphology on its fitted ensemble, its fit alone and the default twin (studies in
    ``--studies`` order; one ``run_study`` per morphology and twin, as ``hilgait study --twin MORPH=FILE``), every run's best
    walked on the rig and predicted by the three twins. Resumable; saved after every study."""
    from hilgait.sim_twin.outside.spec import load_outside  # the outside rig: only this mode needs MuJoCo

    rig = load_outside(REALITY_FILES / "outside.toml")
    args.work.mkdir(parents=True, exist_ok=True)
    files: dict[tuple[str, str], Path | None] = {}
    physics: dict[str, dict[str, TwinPhysics]] = {}
    for m in morphs:
        ens = load_physics(Path(args.ensembles.format(m)))
        assert len(ens.ensemble) >= 2, f"{args.ensembles.format(m)}: not an ensemble"
        files["ensemble", m], files["fitted", m], files["default", m] = args.work / f"ensemble-{m}.toml", args.work / f"fitted-{m}.toml", None
        save_physics(ens, files["ensemble", m])
        save_physics(ens.centre(), files["fitted", m])
        physics[m] = {"default": TwinPhysics(), "fitted": ens.centre(), "ensemble": ens}
    done = json.loads(args.out.read_text()) if args.out.exists() else {}
    results: dict[str, Any] = done.get("results", {})
    cpu: dict[str, float] = done.get("cpu_s", {})
    for study in args.studies.split(","):
        for m in morphs:
            if study in results.get(m, {}):
                continue
            c = time.process_time()
            folder = args.work / f"{study}-{m}"
            run_study(folder, [m], seeds, args.pop, args.gens, args.workers, None, files[study, m])
            runs = run_bests(folder, m, seeds)
            for r in runs:
                g = np.asarray(r["genome"], dtype=float)
                for name, ph in physics[m].items():
                    r[f"{name}_twin_members"] = [_walk(TwinEvaluator(m, TrialConfig(), physics=mb), g) for mb in ph.members()]
                    r[f"{name}_twin_speed"] = float(np.mean(r[f"{name}_twin_members"]))
                r["rig_speeds"] = [_walk(RealityEvaluator(m, TrialConfig(), rig, OUTSIDE_REWALK_TRIAL + k), g) for k in range(1, args.walks + 1)]
                r["rig_mean"] = float(np.mean(r["rig_speeds"]))
            best = max(runs, key=lambda r: r["fitness"])
            results.setdefault(m, {})[study] = {"runs": runs, "best": best, "rig_mean_over_runs": float(np.mean([r["rig_mean"] for r in runs])),
                                                "rig_best_of_runs": float(max(r["rig_mean"] for r in runs))}
            cpu[f"{study} {m}"] = round(time.process_time() - c, 1)  # this process (the pool workers' CPU not counted)
            print(f"  {study} study, {m}: best claims {best['speed']:.3f} (fitness {best['fitness']:.3f}), walks {best['rig_mean']:.3f} on the rig; "
                  f"runs' rig means {[round(r['rig_mean'], 3) for r in runs]}", flush=True)
            orderings = {}
            for s in results.get(morphs[0], {}):
                if all(s in results.get(mm, {}) for mm in morphs):
                    orderings[f"{s} twin: its best gait's claim"] = {mm: results[mm][s]["best"]["speed"] for mm in morphs}
                    orderings[f"the rig, re-walking the {s} study's best gait"] = {mm: results[mm][s]["best"]["rig_mean"] for mm in morphs}
                    orderings[f"the rig, mean over the {s} study's run bests"] = {mm: results[mm][s]["rig_mean_over_runs"] for mm in morphs}
            doc = {"rig": "outside", "morphologies": morphs, "seeds": seeds, "mutations": list(MUTATIONS), "pop": args.pop, "gens": args.gens,
                   "walks": args.walks, "rewalk_first_trial": OUTSIDE_REWALK_TRIAL + 1, "ensembles": args.ensembles, "workers": args.workers,
                   "cpu_s": cpu, "load_average": [*done.get("load_average", []), [f"{study} {m}", *os.getloadavg()]],
                   "results": results, "orderings": {k: {"order": ordering(v), "values": v} for k, v in orderings.items()}}
            done = doc
            args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    for k, v in done.get("orderings", {}).items():
        print(f"| {k} | {v['order']} | {', '.join(f'{m} {x:.3f}' for m, x in v['values'].items())} |")


def _walk(evaluator: TwinEvaluator | RealityEvaluator, genome: np.ndarray) -> float:
    try:
        return float(evaluator(genome).speed)
    finally:
        evaluator.close()


def ordering(values: dict[str, float]) -> str:
    return " > ".join(sorted(values, key=lambda m: -values[m]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", default="soft")
    ap.add_argument("--morphologies", default=",".join(MORPHS))
    ap.add_argument("--gaits", type=int, default=40, help="record design: LHS gaits (twin_fit.py's default)")
    ap.add_argument("--rewalk", type=int, default=10, help="record design: the fastest walked again")
    ap.add_argument("--seed", type=int, default=1, help="record design and fit seed")
    ap.add_argument("--evaluations", type=int, default=120, help="fit: CMA-ES evaluations (twin_fit.py's table: 120)")
    ap.add_argument("--periods", type=int, default=2, help="fit: scored periods replayed (twin_fit.py's table: 2)")
    ap.add_argument("--pop", type=int, default=16)
    ap.add_argument("--gens", type=int, default=10)
    ap.add_argument("--seeds", default="1", help="study seeds (x the 3 mutation probabilities)")
    ap.add_argument("--walks", type=int, default=5, help="re-walks of each best gait on the reality rig")
    ap.add_argument("--no-reality-study", action="store_true", help="skip the same-budget evolution on the reality rig")
    ap.add_argument("--work", type=Path, default=None, help="run folders and fitted twins (default /tmp/twin_study-<rig>)")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "twin_study.json")
    ap.add_argument("--outside", action="store_true", help="the study on the outside rig: each morphology's fitted ensemble, its fit, the default")
    ap.add_argument("--ensembles", default=str(ENSEMBLES), help="--outside: each morphology's ensemble file ({} = the morphology)")
    ap.add_argument("--studies", default="ensemble,fitted,default", help="--outside: the twins studied, in this order")
    ap.add_argument("--workers", type=int, default=1, help="--outside: the study's pool workers")
    args = ap.parse_args()
    if args.outside:
        args.rig = "outside"
        args.out = args.out if args.out != ap.get_default("out") else Path(__file__).parent / "results" / "twin_study-outside.json"
    args.work = args.work or Path(f"/tmp/twin_study-{args.rig}")
    morphs, seeds = args.morphologies.split(","), [int(s) for s in args.seeds.split(",")]
    if args.outside:
        outside_main(args, morphs, seeds)
        return
    reality_file = REALITY_FILES / f"{args.rig}.toml"
    started = time.monotonic()
    wall: dict[str, float] = {}

    t = time.monotonic()
    fits = {m: fitted_twin(args.rig, m, args) for m in morphs}
    wall["fits_s"] = time.monotonic() - t

    studies = [s for s in STUDIES if not (s == "reality" and args.no_reality_study)]
    folders: dict[tuple[str, str], Path] = {}
    for study in studies:
        t = time.monotonic()
        for m in morphs:
            twin = {"default": None, "fitted": fits[m][0], "reality": reality_file}[study]
            folders[study, m] = args.work / (study if study != "fitted" else f"fitted-{m}")
            if study == "fitted":  # its own twin per morphology
                run_study(folders[study, m], [m], seeds, args.pop, args.gens, 1, None, twin)
            elif m == morphs[0]:  # one physics for all morphologies: one run_study, as `hilgait study [--twin FILE]`
                run_study(folders[study, m], morphs, seeds, args.pop, args.gens, 1, None, twin)
        wall[f"study_{study}_s"] = time.monotonic() - t

    t = time.monotonic()
    results: dict[str, Any] = {}
    for m in morphs:
        physics = {"default": TwinPhysics(), "fitted": load_physics(fits[m][0]), "reality": reality(args.rig)}
        per_study = {}
        for study in studies:
            runs = run_bests(folders[study, m], m, seeds)
            for r in runs:
                r.update(rewalk(m, r["genome"], physics, args.walks))
            best = max(runs, key=lambda r: r["fitness"])
            per_study[study] = {"runs": runs, "best": best, "reality_mean_over_runs": float(np.mean([r["reality_mean"] for r in runs]))}
        results[m] = {"fit": fits[m][1], "studies": per_study}
    wall["rewalk_s"] = time.monotonic() - t
    wall["total_s"] = time.monotonic() - started

    # the speed each study's own physics gives its best gait, and the best gait's re-walks on the rig
    orderings = {
        "default twin (its best gait's speed)": {m: results[m]["studies"]["default"]["best"]["default_twin_speed"] for m in morphs},
        "fitted twin (its best gait's speed)": {m: results[m]["studies"]["fitted"]["best"]["fitted_twin_speed"] for m in morphs},
        **{f"reality, re-walking the {s} study's best gait": {m: results[m]["studies"][s]["best"]["reality_mean"] for m in morphs} for s in studies},
        **{f"reality, mean over runs of the {s} study's run bests": {m: results[m]["studies"][s]["reality_mean_over_runs"] for m in morphs}
           for s in studies},
        "paper's robot": {m: PAPER_ROBOT[m] for m in morphs},
    }
    doc = {
        "rig": args.rig, "morphologies": morphs, "seeds": seeds, "mutations": list(MUTATIONS), "pop": args.pop, "gens": args.gens,
        "walks": args.walks, "fit": {"gaits": args.gaits, "rewalk": args.rewalk, "evaluations": args.evaluations, "periods": args.periods},
        "workers": 1, "wall": wall, "results": results,
        "orderings": {k: {"order": ordering(v), "values": v} for k, v in orderings.items()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1, default=float) + "\n")

    def pm(r: dict[str, Any]) -> str:
        return f"{r['reality_mean']:.3f} +/- {r['reality_std']:.3f}"

    runs_per = len(MUTATIONS) * len(seeds)
    print(f"\nrig {args.rig}; study GA pop {args.pop} x {args.gens} gens, {runs_per} runs per morphology (mutation {list(MUTATIONS)} x seeds {seeds})")
    print("\n| morphology | study on | best gait: speed on the default twin | on the fitted twin | on the reality rig (re-walked) "
          f"| rig, mean over the {runs_per} runs' bests |")
    print("|---|---|---|---|---|---|")
    for m in morphs:
        for s in studies:
            st = results[m]["studies"][s]
            b = st["best"]
            print(f"| {m} | {s} | {b['default_twin_speed']:.3f} | {b['fitted_twin_speed']:.3f} | {pm(b)} | {st['reality_mean_over_runs']:.3f} |")
    print("\n| ordering by | order | speeds (m/s) |\n|---|---|---|")
    for k, v in orderings.items():
        print(f"| {k} | {ordering(v)} | {', '.join(f'{m} {v[m]:.3f}' for m in sorted(v, key=lambda m: -v[m]))} |")
    print("\n" + ", ".join(f"{k} {v / 60:.1f} min" for k, v in wall.items()) + f"; {args.out}")


if __name__ == "__main__":
    main()
