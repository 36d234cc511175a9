"""Several rigs, one session (issue 23 item 6): makespan on 1, 2 and 3 virtual rigs, the cost of a rig dropping out,
and the rig effect's estimate against the truth the reality files set.

Usage: nice -n 10 .venv/bin/python benchmarks/fleet.py [--pop 6] [--gens 3] [--periods 4] [--no-rests] [--skip dropout,effect]

1. Makespan: the same dry-run session (GA, seed 1, pop a multiple of 1, 2 and 3) on ``dry-run --rigs N`` for N = 1, 2, 3:
   its makespan in rig time (the largest of the rigs' simulated clocks at the end: deterministic) and its wall time and
   CPU time (the children this process reaped: the head; Ray's workers are not all counted) on this box, with the load
   average. A single rig walks every trial and so heats up: it rests (torque off until 50 C) when a servo passes 55 C,
   which N rigs sharing the trials may never need; ``--no-rests`` raises ``warm_c`` to 68 C to measure the dispatch alone.
2. A rig dropping out: the 3-rig session again, one rig's Ray worker killed (SIGKILL) once a third of the trials are
   journaled: the makespan of the two that remain, against the 3-rig and 2-rig sessions' (nothing lost: every slot valid).
3. The rig effect: two virtual rigs, the twin's physics and --reality FILE (default examples/reality/soft.toml), walking
   a session with the reference gait every 3 trials and 3 re-walks of the top 3: the report's estimates (the reference
   gait's per-rig means, the shared candidates' offsets) against the truth on the fast path (RealityEvaluator: the
   reference gait and 20 random gaits walked on each reality, the mean difference of their speeds).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HILGAIT = [sys.executable, "-m", "hilgait.cli"]


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _ancestors(pid: int) -> list[int]:
    out = []
    while pid > 1:
        try:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            break
        out.append(pid)
    return out


def walking_rig(under: int) -> int | None:
    """A Ray worker walking a trial that descends from process ``under`` (this benchmark's session: its own local Ray)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if cmd.startswith(b"ray::RigWorker.walk") and under in _ancestors(int(pid)):
            return int(pid)
    return None


def session(folder: Path, argv: list[str], kill_after: int | None = None) -> dict:
    """One dry run over virtual rigs; its rig clocks, wall and CPU time, valid slots (and the rig killed)."""
    t0, c0 = time.monotonic(), children_cpu()
    p = subprocess.Popen([*HILGAIT, "dry-run", *argv, "--out", str(folder)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = None
    while kill_after is not None and killed is None and p.poll() is None:
        db = folder / "journal.sqlite"
        if db.exists() and sqlite3.connect(db).execute("SELECT count(*) FROM trials").fetchone()[0] >= kill_after:
            victim = walking_rig(p.pid)
            if victim is not None:
                os.kill(victim, signal.SIGKILL)
                killed = victim
        time.sleep(0.05)
    out, _ = p.communicate()
    if p.returncode != 0:
        raise SystemExit(out)
    db = sqlite3.connect(folder / "journal.sqlite")
    clocks = json.loads(db.execute("SELECT json FROM meta WHERE key = 'fleet_clocks'").fetchone()[0])
    slots = db.execute("SELECT count(DISTINCT generation || '-' || slot) FROM trials WHERE valid = 1").fetchone()[0]
    invalid = db.execute("SELECT count(*) FROM trials WHERE valid = 0").fetchone()[0]
    return {"clocks": clocks, "makespan": max(clocks.values()), "wall": time.monotonic() - t0, "cpu": children_cpu() - c0, "slots": slots, "invalid": invalid,
            "killed": killed}


def truth(reality: Path, n: int, periods: int, warmup: int, seed: int = 7) -> dict:
    """The reference gait and ``n`` random gaits walked on each reality on the fast path: speeds and the mean difference."""
    from hilgait.gait.genome import default_genome, genome_length
    from hilgait.morphology import morphology
    from hilgait.sim_twin.evaluate import RealityEvaluator
    from hilgait.sim_twin.physics import TwinPhysics
    from hilgait.sim_twin.reality import load_reality
    from hilgait.trial.plan import TrialConfig

    morph = morphology("active")
    genomes = [default_genome(morph), *np.random.default_rng(seed).uniform(0, 1, (n, genome_length(morph)))]
    config = TrialConfig(periods=periods, warmup_periods=warmup)
    speeds = {}
    for name, physics in (("twin", TwinPhysics()), (reality.stem, load_reality(reality))):
        ev = RealityEvaluator("active", config, physics=physics)
        try:
            speeds[name] = np.array([ev(np.asarray(g, dtype=float), k + 1).speed for k, g in enumerate(genomes)])
        finally:
            ev.close()
    a, b = speeds["twin"], speeds[reality.stem]
    return {"reference": float(a[0] - b[0]), "random_mean": float(np.mean(a[1:] - b[1:])), "all_mean": float(np.mean(a - b)),
            "random_std": float(np.std(a[1:] - b[1:], ddof=1))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=6)
    ap.add_argument("--gens", type=int, default=3)
    ap.add_argument("--periods", type=int, default=4)
    ap.add_argument("--reality", type=Path, default=Path("examples/reality/soft.toml"))
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: makespan, dropout, effect")
    ap.add_argument("--no-rests", action="store_true", help="[safety] warm_c 68 C: no thermal rest in any session (the dispatch alone)")
    args = ap.parse_args()
    skip = set(args.skip.split(","))
    print(f"load average at the start: {os.getloadavg()}  ({os.cpu_count()} cores)")
    common = ["--pop", str(args.pop), "--gens", str(args.gens), "--periods", str(args.periods), "--warmup", "1", "--rewalk", "0", "--seed", "1"]
    tmp = Path(tempfile.mkdtemp(prefix="fleet-bench-"))
    if args.no_rests:
        (tmp / "no-rests.toml").write_text("[safety]\nwarm_c = 68.0\nstart_max_c = 69.0\n")
        common += ["--config", str(tmp / "no-rests.toml")]
    runs = {}
    if "makespan" not in skip:
        for n in (1, 2, 3):
            runs[n] = r = session(tmp / f"r{n}", ["--rigs", str(n), *common])
            print(f"{n} rig(s): makespan {r['makespan']:.1f} s rig time ({', '.join(f'{k} {v:.1f}' for k, v in r['clocks'].items())}), "
                  f"speed-up {runs[1]['makespan'] / r['makespan']:.2f}x; wall {r['wall']:.1f} s, CPU {r['cpu']:.1f} s; "
                  f"{r['slots']} slots valid, {r['invalid']} invalid; load {os.getloadavg()[0]:.1f}", flush=True)
    if "dropout" not in skip:
        third = args.pop * args.gens // 3
        r = session(tmp / "drop", ["--rigs", "3", *common], kill_after=third)
        base = f" (3 rigs {runs[3]['makespan']:.1f} s, 2 rigs {runs[2]['makespan']:.1f} s)" if 3 in runs else ""
        print(f"3 rigs, one killed after {third} trials: makespan {r['makespan']:.1f} s rig time{base}; "
              f"clocks {', '.join(f'{k} {v:.1f}' for k, v in r['clocks'].items())}; {r['slots']} slots valid (of {args.pop * args.gens}), "
              f"{r['invalid']} invalid; wall {r['wall']:.1f} s; load {os.getloadavg()[0]:.1f}", flush=True)
    if "effect" not in skip:
        twin_file = tmp / "twin.toml"
        twin_file.write_text("version = 1\n")
        real = tmp / args.reality.name
        real.write_text(args.reality.read_text())
        folder = tmp / "effect"
        cfg = tmp / "effect.toml"
        cfg.write_text("[session]\nreference_every = 3\nrewalk_top = 3\n")
        session(folder, ["--realities", f"{twin_file},{real}", "--config", str(cfg), "--pop", "6", "--gens", "3", "--periods", str(args.periods),
                         "--warmup", "1", "--rewalk", "3", "--seed", "1"])
        from hilgait.trials.app.compare.rigs import rig_effects, rig_lines
        from hilgait.trials.session.journal import Journal

        with Journal.open(folder) as j:
            effects = rig_effects(j)
        for line in rig_lines(effects):
            print(line)
        e = {x.rig: x for x in effects}
        est_ref = e["twin"].reference_mean() - e[real.stem].reference_mean()
        est_shared = e["twin"].shared_mean() - e[real.stem].shared_mean()
        t = truth(args.reality, 20, args.periods, 1)
        print(f"rig effect twin - {real.stem} (m/s): estimated from the reference gait {est_ref:+.3f}, from the shared candidates {est_shared:+.3f}; "
              f"truth on the fast path: reference gait {t['reference']:+.3f}, 20 random gaits {t['random_mean']:+.3f} (sd {t['random_std']:.3f}), "
              f"all 21 {t['all_mean']:+.3f}", flush=True)
    print(f"load average at the end: {os.getloadavg()}; sessions in {tmp}")


if __name__ == "__main__":
    main()
