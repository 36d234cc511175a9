"""The ``Optimizer`` boundary: ask/tell over genomes in [0, 1]^n, with a JSON state.

Every optimizer is deterministic given its injected ``numpy.random.Generator``:
``ask()`` returns the population to evaluate next and does not consume
randomness (repeated calls return the same genomes until ``tell``), so the
state stored after a ``tell`` decides the next ``ask``, on this machine.

On another machine a recomputed ``ask`` may differ in its last bits (numpy's
SIMD kernels and LAPACK are chosen by CPU) or more (an eigenvector's sign).
So the session journals every batch when it is asked, and on resume hands
the journaled batch back with ``adopt``: from then on ``ask`` returns it and
``tell`` takes it. What was walked is what is told, on any machine.

``Observer`` is a capability beside the boundary: an optimizer with a model
(bo) also takes walks it did not ask for (``observe``), a rig session's elite
and reference checks.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Optimizer(Protocol):
    dim: int
    generation: int  # number of completed tells
    generations: int  # the budget in generations (bo: its trial budget over the batch size)
    accepts_infeasible: bool  # tell() takes NaN for a genome that failed for reasons of its own (bo); else it needs a score

    def ask(self) -> np.ndarray:
        """The next population to evaluate, shape (k, dim), genes in [0, 1]."""

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        """Report the fitness (higher is better) of the genomes ``ask()`` returned."""

    def stop(self) -> list[str]:
        """Reasons to stop (empty while the run should go on)."""

    def inject(self, genomes: Sequence[Sequence[float]]) -> None:
        """A warm start: these genomes take the first slots of the next ``ask`` (kept in ``state``)."""

    def adopt(self, genomes: np.ndarray) -> float:
        """This generation's batch as journaled replaces the recomputed ``ask`` (the journal wins);
        returns the largest per-gene difference between the two (0.0 on the machine that asked)."""

    def state(self) -> dict[str, Any]:
        """A JSON-able dict from which ``restore`` rebuilds this optimizer exactly."""


@runtime_checkable
class Observer(Protocol):
    """An optimizer that also learns from walks it did not ask for (bo: its GP), such as a rig session's elite and
    reference re-walks. A capability, not part of ``Optimizer``: the GA's, CMA-ES's and random search's updates are
    defined on their own populations, and a no-op ``observe`` would claim they use evidence they drop.
    """

    @property
    def observed(self) -> int | None:
        """Walks observed so far, in the order given (the session's cursor into its checks); None: observes nothing."""

    def observe(self, genomes: np.ndarray, fitnesses: np.ndarray, *, noise: bool = True) -> None:
        """Walks of known genomes, kept until the next ``tell`` (not counted in the budget, the pending ask unchanged);
        ``noise=False``: not evidence on the trial-to-trial noise (a drifting reference gait)."""


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """The bit generator state of ``rng`` (JSON-able: ints and strings)."""
    return dict(rng.bit_generator.state)


def rng_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A Generator restored from ``rng_state`` output, bit for bit."""
    bit_generator = getattr(np.random, state["bit_generator"])()
    bit_generator.state = state
    return np.random.Generator(bit_generator)


def budget_stop(generation: int, generations: int) -> list[str]:
    """The generation budget's stop reason, the same for every optimizer."""
    return [f"generations: {generation} >= {generations}"] if generation >= generations else []


def to_list(a: np.ndarray) -> list:
    """Floats as JSON numbers (``repr`` round-trips float64 exactly)."""
    return np.asarray(a, dtype=float).tolist()


def check_adopt(asked: np.ndarray, genomes: np.ndarray) -> tuple[np.ndarray, float]:
    """Validate a journaled batch against the recomputed ask: the same shape, genes in [0, 1].

    Returns the batch as float64 and max |batch - asked| (how far this machine's ask drifted).
    """
    g = np.array(genomes, dtype=float)
    if g.shape != asked.shape or not np.isfinite(g).all() or g.min(initial=0.0) < 0.0 or g.max(initial=0.0) > 1.0:
        raise ValueError(f"a journaled batch must be {asked.shape[0]} genomes of {asked.shape[1]} genes in [0, 1], got shape {g.shape}")
    return g, float(np.abs(g - asked).max(initial=0.0))


def check_tell(expected: np.ndarray, genomes: np.ndarray, fitnesses: np.ndarray, *, infeasible_ok: bool = False) -> np.ndarray:
    """Validate a tell against the asked population; returns fitnesses as float64.

    ``infeasible_ok``: NaN marks an infeasible genome (bo); an infinite fitness is never valid.
    """
    genomes = np.asarray(genomes, dtype=float)
    f = np.asarray(fitnesses, dtype=float)
    if genomes.shape != expected.shape or not np.array_equal(genomes, expected):
        raise ValueError(f"tell() needs exactly the {expected.shape[0]} genomes ask() returned, in order")
    if f.shape != (expected.shape[0],):
        raise ValueError(f"tell() needs one fitness per genome: {expected.shape[0]}, got shape {f.shape}")
    if infeasible_ok and np.isinf(f).any():
        raise ValueError("tell() got an infinite fitness: NaN marks an infeasible genome, inf is never valid")
    if not infeasible_ok and not np.isfinite(f).all():
        raise ValueError("tell() got a NaN/inf fitness: re-run invalid trials before telling")
    return f


def check_inject(genomes: Sequence[Sequence[float]], dim: int, pop: int) -> np.ndarray:
    """Validate genomes to inject: at most ``pop`` of ``dim`` genes in [0, 1]; returns them as float64 rows."""
    g = np.asarray(genomes, dtype=float).reshape(-1, dim) if len(genomes) else np.empty((0, dim))
    if g.shape[0] > pop or not np.isfinite(g).all() or g.min(initial=0.0) < 0.0 or g.max(initial=0.0) > 1.0:
        raise ValueError(f"inject() takes at most {pop} genomes of {dim} genes in [0, 1], got shape {g.shape}")
    return g


def check_state(state: dict[str, Any], kind: str) -> None:
    if not isinstance(state, dict) or state.get("kind") != kind:
        got = state.get("kind") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"optimizer state is for {got!r}, not {kind!r}")
