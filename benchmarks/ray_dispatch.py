"""Ray on the twin: how fast a --ray address with no head is refused, what one slow actor costs a generation
(round robin up front, as before issue 18, vs pull-based), and how fast SIGTERM ends a session.

Usage: .venv/bin/python benchmarks/ray_dispatch.py [--pop 16] [--gens 3] [--slow 2.0]
The slow actor sleeps ``--slow`` times a trial's own walking time after every trial (a node 3x slower at the
default). Prints the machine's load average: on a shared machine the times mean little without it.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.outcome import Outcome
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult
from hilgait.trials.evaluation.twin import RayEvaluator, SerialEvaluator, _RayWorker

HILGAIT = [sys.executable, "-m", "hilgait"]


def slow_worker(extra: float) -> type:
    class Slow(_RayWorker):
        def evaluate(self, genome: np.ndarray, trial: int) -> TrialResult:
            t0 = time.perf_counter()
            result = super().evaluate(genome, trial)
            time.sleep(extra * (time.perf_counter() - t0))
            return result

    return Slow


class OneSlow(RayEvaluator):
    """Two actors, the first one slow (replaced by a ``slow_worker`` actor)."""

    def __init__(self, morphology_name: str, config: TrialConfig, extra: float) -> None:
        import ray

        super().__init__(morphology_name, config, workers=2)
        ray.kill(self._actors[0])
        slow: Any = ray.remote(num_cpus=1)(slow_worker(extra))
        self._actors[0] = slow.remote(morphology_name, config, TwinPhysics())


class OneSlowRoundRobin(OneSlow):
    """The dispatch before issue 18: genome i to actor i mod workers, all submitted up front."""

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        import ray

        first, self.next_trial = self.next_trial, self.next_trial + len(genomes)
        refs = [self._actors[i % self.workers].evaluate.remote(np.asarray(g, dtype=float), first + i) for i, g in enumerate(genomes)]
        for ref in refs:
            yield Outcome(ray.get(ref))


def generations(evaluator: RayEvaluator, batches: list[list[np.ndarray]]) -> tuple[list[float], list[Any]]:
    list(evaluator.evaluate(batches[0][:2]))  # warm both actors' twins
    times, results = [], []
    for batch in batches:
        t0 = time.perf_counter()
        results += [o.result for o in evaluator.evaluate(batch)]
        times.append(time.perf_counter() - t0)
    evaluator.close()
    return times, results


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def refuse(address: str, out: Path) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run([*HILGAIT, "evolve", "--robot", "twin", "--ray", address, "--out", str(out)], capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    written = "WROTE " + str(out) if out.exists() else "nothing written"
    return time.perf_counter() - t0, f"exit {proc.returncode}, {len(lines)} stderr line(s), {written}: {lines[-1][:100]}..."


def sigterm_exit(backend: list[str], out: Path) -> float:
    """Seconds from SIGTERM (sent once the session journaled a trial) to the command's exit."""
    cmd = [*HILGAIT, "evolve", "--robot", "twin", "--pop", "8", "--gens", "50", "--periods", "2", "--warmup", "0", *backend, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / "journal.sqlite"
    while not journal.exists() and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(2.0)  # a few trials in
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=120)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pop", type=int, default=16)
    ap.add_argument("--gens", type=int, default=3)
    ap.add_argument("--slow", type=float, default=2.0, help="the slow actor sleeps this many times each trial's walking time")
    args = ap.parse_args()
    print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()), f"on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([*HILGAIT, "evolve", "--help"], capture_output=True, check=True)
        print(f"`hilgait evolve --help` (start-up alone): {time.perf_counter() - t0:.2f} s")
        # refused, refused, TEST-NET-2 (unroutable: the connect times out; a sandbox's egress proxy may take it and answer gRPC)
        for address in ("127.0.0.1:1", f"127.0.0.1:{free_port()}", "198.51.100.1:6379"):
            seconds, what = refuse(address, Path(tmp) / "refused")
            print(f"--ray {address:18s} refused in {seconds:5.2f} s  ({what})")

        config = TrialConfig()
        rng = np.random.default_rng(0)
        batches = [list(rng.random((args.pop, genome_length(morphology("active"))))) for _ in range(args.gens)]
        serial = SerialEvaluator("active", config)
        t0 = time.perf_counter()
        expected = [o.result for b in batches for o in serial.evaluate(b)]
        serial.close()
        per_trial = (time.perf_counter() - t0) / (args.pop * args.gens)
        print(f"serial: {per_trial:.3f} s a trial; 2 actors, one sleeping {args.slow:g}x each trial's time ({1 + args.slow:g}x slower), pop {args.pop}")
        for name, make in (("round robin (before)", OneSlowRoundRobin), ("pull-based (now)", OneSlow)):
            times, results = generations(make("active", config, args.slow), batches)
            print(f"{name:22s} generation {np.mean(times):5.2f} s (each: {', '.join(f'{t:.2f}' for t in times)})   identical to serial: {results == expected}")

        for name, backend in (("pool (2)", ["--workers", "2"]), ("local Ray (2)", ["--ray", "--workers", "2"])):
            print(f"SIGTERM -> exit, {name}: {sigterm_exit(backend, Path(tmp) / name.split()[0]):.2f} s")
    print("load average (1, 5, 15 min) after: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))


if __name__ == "__main__":
    main()
