"""Staged identification on the outside rig (docs/benchmarks.md, "Staged identification: the servo bench"; issue 19 item 2).

1. The servo bench (``twin record --bench``'s design, left leg, 30 trials) on the outside rig lifted, hub locked
   (in process: ``simulated_bench``); ``twin fit`` of the servo constants alone on it (``BENCH_PARAMS``: the ax18 law's
   five, the gear's friction, the back-EMF), with the load register in the loss and without (the loads left out, as a
   rig that logs none; ``--skip-no-loads`` leaves that fit out).
2. ``--gaits`` walking trials (a Latin hypercube, short trials) on the outside rig; ``twin fit`` walking-only
   (its defaults: the servo's five constants and the body's three) and staged (the bench's servo, fitted with loads, fixed; the
   body's three constants fitted), with the same budget.
3. ``--unseen`` random gaits walked once on the rig and predicted by each twin: Spearman, median |speed error|.

    nice .venv/bin/python benchmarks/bench_identification.py --evaluations 36
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.evaluate import RealityEvaluator, TwinEvaluator
from hilgait.sim_twin.fit import FitSpec, LoggedReality, fit, physics_value
from hilgait.sim_twin.fit.spec import BODY_PARAMS
from hilgait.sim_twin.outside.spec import load_outside
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.bench import bench_design
from hilgait.trial.plan import TrialConfig
from hilgait.trials.app.identify import BENCH_PARAMS
from hilgait.trials.app.servo_bench import simulated_bench

RIG = Path(__file__).resolve().parents[1] / "examples" / "reality" / "outside.toml"
SERVO = BENCH_PARAMS  # twin fit BENCH's default subset (the ax18 law's five, the gear's friction, the back-EMF)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--morphology", default="active")
    ap.add_argument("--gaits", type=int, default=24)
    ap.add_argument("--unseen", type=int, default=12)
    ap.add_argument("--evaluations", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-no-loads", action="store_true", help="leave out the bench fit without the load register (saves a sixth of the CPU)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "bench-identification.json")
    a = ap.parse_args()
    rig, morph = load_outside(RIG), morphology(a.morphology)
    config = TrialConfig(periods=6, warmup_periods=1)
    out: dict = {"rig": str(RIG.name), "morphology": morph.name, "evaluations": a.evaluations, "trial": "1 warm-up + 6 scored periods"}
    t0 = time.monotonic()

    def save() -> None:  # after every stage: a run stopped half-way keeps what it measured
        out["wall_s"] = round(time.monotonic() - t0, 1)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # the fits' pool workers, once each pool has ended
        out["cpu_s"] = round(time.process_time() + kids.ru_utime + kids.ru_stime, 1)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(out, indent=1) + "\n")

    bench = simulated_bench(morph, rig, bench_design(morph))
    out["bench"] = {"trials": len(bench), "logged_s": float(sum(r.t[-1] for r in bench)), "record_wall_s": round(time.monotonic() - t0, 1)}
    print(f"bench: {len(bench)} trials, {out['bench']['logged_s']:.0f} s logged, {out['bench']['record_wall_s']} s", flush=True)
    no_loads = [replace(r, load=np.full_like(r.load, np.nan)) for r in bench]
    servo_fits = {}
    for name, recs in (("with loads", bench), *((("without loads", no_loads),) if not a.skip_no_loads else ())):
        t = time.monotonic()
        rep = fit(recs, [f"bench-{i}" for i in range(len(recs))], FitSpec(params=SERVO, evaluations=a.evaluations, workers=a.workers, ensemble=0),
                  TwinPhysics(servo="ax18"))
        best = rep.best()
        servo_fits[name] = rep.physics
        out[f"servo fit {name}"] = {
            "params": {k: physics_value(rep.physics, k) for k in SERVO}, "train_loss": [best.train_loss_start, best.train_loss],
            "held_out_joint_rms_deg": [rep.default["joint_rms_deg"], best.validation["joint_rms_deg"]], "wall_s": round(time.monotonic() - t, 1),
        }
        print(name, json.dumps(out[f"servo fit {name}"]), flush=True)
        save()
    genomes = latin_hypercube(a.gaits, genome_length(morph), np.random.default_rng(1))
    walker = LoggedReality(morph.name, config, rig, 1)  # type: ignore[arg-type]
    t = time.monotonic()
    logged = [walker.walk(g).log for g in genomes]
    walker.close()
    out["walk_record_wall_s"] = round(time.monotonic() - t, 1)
    walks = [w for w in logged if w is not None]
    twins = {"default": TwinPhysics()}
    for name, spec, base in (
        ("walking only", FitSpec(evaluations=a.evaluations, workers=a.workers, ensemble=0), TwinPhysics()),
        ("bench + walking", FitSpec(params=BODY_PARAMS, evaluations=a.evaluations, workers=a.workers, ensemble=0), servo_fits["with loads"]),
    ):
        t = time.monotonic()
        rep = fit(walks, [f"walk-{i}" for i in range(len(walks))], spec, base)
        best = rep.best()
        twins[name] = rep.physics
        out[f"walk fit {name}"] = {
            "params": {k: physics_value(rep.physics, k) for k in (*SERVO, *BODY_PARAMS)},
            "held_out": {k: best.validation[k] for k in ("spearman", "median_abs_speed_error_m_s", "joint_rms_deg", "loss")},
            "wall_s": round(time.monotonic() - t, 1),
        }
        print(name, json.dumps(out[f"walk fit {name}"]), flush=True)
        save()
    unseen = np.random.default_rng(7).random((a.unseen, genome_length(morph)))
    rig_ev = RealityEvaluator(morph.name, config, rig, 50_001)
    measured = np.array([rig_ev(g).speed for g in unseen])
    rig_ev.close()
    for name, phys in twins.items():
        ev = TwinEvaluator(morph.name, config, physics=phys)
        pred = np.array([ev(g).speed for g in unseen])
        ev.close()
        out[f"unseen {name}"] = {"spearman": float(spearmanr(pred, measured).statistic), "median_abs_error_m_s": float(np.median(np.abs(pred - measured)))}
        print("unseen", name, json.dumps(out[f"unseen {name}"]), flush=True)
    save()
    print(f"written to {a.out} ({out['wall_s']} s)")


if __name__ == "__main__":
    main()
