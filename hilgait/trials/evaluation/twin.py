"""Batch evaluation of genomes on the twin: serial, a local process pool, or Ray.

Each is an ``Evaluator`` (``hilgait.trials.trial.outcome``): ``evaluate(genomes)``
yields one ``Outcome`` per genome, in index order, as each finishes (so the
session journals trial by trial).

Every backend runs the same deterministic ``TwinEvaluator`` (one per worker
process, per morphology, trial settings and physics), and results are ordered
by index, so a seed gives the same results on any backend and worker count.
The physics (``TwinPhysics``: the session's twin, or a reality file) travels to
the workers as data with each task. Trials are numbered in the order the
genomes are given, from ``first_trial`` (a session passes its journal's next
attempt number, so a resumed session numbers its trials as the uninterrupted
one did): a physics with per-trial variation or reading noise draws from that
number, on whichever worker walks it.
"""

from __future__ import annotations

import json
import multiprocessing
import os
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.sim_twin.evaluate import TwinEvaluator
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trials.trial.outcome import Evaluator, Outcome
from hilgait.trials.trial.plan import TrialConfig
from hilgait.trials.trial.result import TrialResult

_WORKER_EVALUATORS: dict[tuple[str, TrialConfig, str], TwinEvaluator] = {}  # per worker process: (morphology, config, physics) -> TwinEvaluator


def physics_key(physics: TwinPhysics) -> str:
    """A hashable, exact identity of a physics (its canonical JSON)."""
    return json.dumps(physics.to_dict(), sort_keys=True)


def evaluate_one(morphology_name: str, config: TrialConfig, genome: np.ndarray, physics: TwinPhysics = TwinPhysics(), trial: int | None = None) -> TrialResult:
    """Run one twin trial (number ``trial``) in this process, reusing this process's ``TwinEvaluator`` for that physics."""
    key = (morphology_name, config, physics_key(physics))
    if key not in _WORKER_EVALUATORS:
        _WORKER_EVALUATORS[key] = TwinEvaluator(morphology_name, config, physics=physics)
    return _WORKER_EVALUATORS[key](genome, trial)


def _evaluate_task(task: tuple[str, TrialConfig, np.ndarray, TwinPhysics, int]) -> TrialResult:
    return evaluate_one(*task)


class SerialEvaluator:
    """All trials in this process, one after another."""

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), physics: TwinPhysics = TwinPhysics(), first_trial: int = 1) -> None:
        self._twin = TwinEvaluator(morphology_name, config, physics=physics)
        self.next_trial = first_trial

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            trial, self.next_trial = self.next_trial, self.next_trial + 1
            yield Outcome(self._twin(np.asarray(g, dtype=float), trial))

    def close(self) -> None:
        self._twin.close()


class PoolEvaluator:
    """A local process pool (spawned, so no forked bullet or thread state); each worker holds its own twin."""

    def __init__(
        self, morphology_name: str, config: TrialConfig = TrialConfig(), workers: int | None = None, physics: TwinPhysics = TwinPhysics(), first_trial: int = 1,
    ) -> None:
        self.workers = workers or os.cpu_count() or 1
        if self.workers < 1:
            raise UserError(f"--workers must be >= 1, got {self.workers}")
        self.morphology_name, self.config, self.physics, self.next_trial = morphology_name, config, physics, first_trial
        self._pool = multiprocessing.get_context("spawn").Pool(self.workers)

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        first, self.next_trial = self.next_trial, self.next_trial + len(genomes)
        tasks = [(self.morphology_name, self.config, np.asarray(g, dtype=float), self.physics, first + k) for k, g in enumerate(genomes)]
        for result in self._pool.imap(_evaluate_task, tasks, chunksize=1):
            yield Outcome(result)

    def close(self) -> None:
        self._pool.terminate()
        self._pool.join()


class _RayWorker:
    """A Ray actor holding its own twin."""

    def __init__(self, morphology_name: str, config: TrialConfig, physics: TwinPhysics) -> None:
        self.morphology_name, self.config, self.physics = morphology_name, config, physics

    def evaluate(self, genome: np.ndarray, trial: int) -> TrialResult:
        return evaluate_one(self.morphology_name, self.config, genome, self.physics, trial)


class RayEvaluator:
    """Ray actors, one per worker: a local Ray (localhost, no dashboard) when ``address`` is None."""

    def __init__(
        self, morphology_name: str, config: TrialConfig = TrialConfig(), workers: int | None = None, address: str | None = None,
        physics: TwinPhysics = TwinPhysics(), first_trial: int = 1,
    ) -> None:
        import ray

        self._started = not ray.is_initialized()
        if self._started:
            if address is None:
                self.workers = workers or os.cpu_count() or 1
                ray.init(num_cpus=self.workers, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)
            else:
                ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
        self.workers = workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
        actor: Any = ray.remote(num_cpus=1)(_RayWorker)  # an actor class (ray's stubs do not type the decorator's result)
        self._actors: list[Any] = [actor.remote(morphology_name, config, physics) for _ in range(self.workers)]
        self.next_trial = first_trial

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        import ray

        first, self.next_trial = self.next_trial, self.next_trial + len(genomes)
        refs = [self._actors[i % self.workers].evaluate.remote(np.asarray(g, dtype=float), first + i) for i, g in enumerate(genomes)]
        for ref in refs:
            yield Outcome(ray.get(ref))

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        self._actors = []
        if self._started:
            ray.shutdown()


def make_evaluator(
    morphology_name: str, config: TrialConfig = TrialConfig(), workers: int | None = None, ray: str | bool | None = None,
    physics: TwinPhysics = TwinPhysics(), first_trial: int = 1,
) -> Evaluator:
    """The backend for ``--workers N`` / ``--ray [ADDRESS]``: Ray if ``ray`` is set ("local" or True = start
    one here), else a process pool, or serial for one worker; every trial walks on ``physics`` (the default
    twin, a ``--twin`` file, or a ``--reality`` file for the fast "rig" path), numbered from ``first_trial``."""
    if ray:
        return RayEvaluator(morphology_name, config, workers, None if ray in (True, "local") else str(ray), physics, first_trial)
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if (workers or os.cpu_count() or 1) == 1:
        return SerialEvaluator(morphology_name, config, physics, first_trial)
    return PoolEvaluator(morphology_name, config, workers, physics, first_trial)
