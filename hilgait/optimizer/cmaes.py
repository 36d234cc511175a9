"""CMA-ES (pycma) behind the ask/tell ``Optimizer`` interface, for small budgets.

pycma minimizes and keeps its state in Python objects that do not serialize
to JSON. Exact resume is by seeded replay: pycma draws all its randomness
through the ``randn`` option, which is bound to the injected Generator; the
JSON state holds that Generator's initial state, the settings, every
told fitness vector and the genomes told with it (``asked``: the batch as
journaled), plus the genomes injected before each generation's ask (a warm
start: pycma's ``inject``). ``from_state`` rebuilds a fresh strategy and
replays ask/tell: each generation is asked again (so the Generator advances
as it did) and told the *stored* genomes with their fitnesses. On the machine
that wrote the state the replay is bit for bit; on another one pycma's
eigendecomposition may differ in its last bits or flip an eigenvector's sign,
so the replayed ask may differ, and the stored batch wins: the strategy is
updated with what was walked (pycma maps a told phenotype it did not send
back to its genotype through the boundary transform). The drift is logged.
States saved before ``asked`` existed replay their own asks, as they did.
Replay costs O(generations) cheap linear-algebra updates, milliseconds for
hardware budgets; the state grows by ``pop * dim`` floats a generation.
Genes are kept in [0, 1] with pycma's ``bounds`` (a boundary transformation).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from hilgait.optimizer.base import budget_stop, check_adopt, check_inject, check_state, check_tell, rng_from_state, rng_state, to_list

log = logging.getLogger(__name__)


class CMAES:
    """pycma's CMA-ES maximizing fitness over [0, 1]^dim, resumable from JSON."""

    kind = "cmaes"
    accepts_infeasible = False  # a failed genome is told the score of a standing robot

    def __init__(
        self, dim: int, rng: np.random.Generator, pop: int | None = None, generations: int = 50, sigma0: float = 0.25, x0: np.ndarray | None = None,
    ) -> None:
        if generations < 1:
            raise ValueError(f"generations must be >= 1, got {generations}")
        if pop is not None and pop < 2:
            raise ValueError(f"CMA-ES population must be >= 2, got {pop}")
        if not sigma0 > 0:
            raise ValueError(f"sigma0 must be > 0, got {sigma0}")
        self.dim, self.generations, self.sigma0 = dim, generations, float(sigma0)
        self.pop = int(pop) if pop is not None else 4 + int(3 * np.log(dim))  # pycma's default
        self._rng0 = rng_state(rng)
        self.rng = rng
        self.x0 = np.full(dim, 0.5) if x0 is None else np.asarray(x0, dtype=float)
        self.history: list[list[float]] = []
        self.asked: list[list[list[float]]] | None = []  # per told generation: the genomes told (None: a state from before)
        self.injected: dict[int, list[list[float]]] = {}  # generation -> genomes injected before its ask
        self.generation = 0
        self._es = self._new_strategy()
        self._pending: np.ndarray | None = None

    def _new_strategy(self):
        import cma

        opts = {
            "popsize": self.pop,
            "bounds": [0.0, 1.0],
            "randn": lambda *shape: self.rng.standard_normal(shape),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "maxiter": self.generations,
        }
        if self.dim == 1:  # pycma 4.x cannot cap a 1-D step at the box ("not yet initialized (dimension needed)"): the bounds alone keep it in
            opts["maxstd"] = float("inf")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return cma.CMAEvolutionStrategy(self.x0.tolist(), self.sigma0, opts)

    def ask(self) -> np.ndarray:
        if self._pending is None:
            self._pending = np.clip(np.array(self._es.ask(), dtype=float), 0.0, 1.0)
            injected = self.injected.get(self.generation, [])
            if injected:  # exactly as given (pycma's boundary transform round trip moves them by ~1e-17)
                self._pending[: len(injected)] = injected
        return self._pending.copy()

    def inject(self, genomes: Sequence[Sequence[float]]) -> None:
        """The genomes become the first candidates of this generation's ask (pycma's ``inject``, unmodified: ``force``)."""
        if self._pending is not None:
            raise ValueError("inject() must come before this generation's ask()")
        g = check_inject(genomes, self.dim, self.pop)
        self.injected.setdefault(self.generation, []).extend(to_list(g))
        self._inject(g)

    def _inject(self, g: np.ndarray) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._es.inject(list(g), force=True)

    def adopt(self, genomes: np.ndarray) -> float:
        """The journaled batch replaces the recomputed ask until ``tell``; returns the largest per-gene drift."""
        self._pending, drift = check_adopt(self.ask(), genomes)
        return drift

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        asked = self.ask()
        f = check_tell(asked, genomes, fitnesses)
        self._tell(f)
        self.history.append(to_list(f))
        if self.asked is not None:
            self.asked.append(to_list(asked))

    def _tell(self, f: np.ndarray) -> None:
        asked = self.ask()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._es.tell(list(asked), (-f).tolist())  # pycma minimizes
        self._pending = None
        self.generation += 1

    def stop(self) -> list[str]:
        reasons = budget_stop(self.generation, self.generations)
        reasons += [f"cma {k}: {v}" for k, v in self._es.stop().items() if k != "maxiter"]
        return reasons

    @property
    def mean(self) -> np.ndarray:
        """The distribution mean (pycma's ``mean`` in genome space)."""
        return np.asarray(self._es.mean, dtype=float)

    def state(self) -> dict[str, Any]:
        state = {
            "kind": self.kind,
            "dim": self.dim,
            "pop": self.pop,
            "generations": self.generations,
            "sigma0": self.sigma0,
            "x0": to_list(self.x0),
            "rng0": self._rng0,
            "history": [list(h) for h in self.history],
            **({} if self.asked is None else {"asked": [[list(x) for x in gen] for gen in self.asked]}),
            "generation": self.generation,
        }
        if self.injected:  # absent without a warm start: a state without the key is a session that never injected
            state["injected"] = {str(g): v for g, v in self.injected.items()}
        return state

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> CMAES:
        check_state(state, cls.kind)
        es = cls(
            int(state["dim"]), rng_from_state(state["rng0"]), pop=int(state["pop"]), generations=int(state["generations"]),
            sigma0=float(state["sigma0"]), x0=np.array(state["x0"], dtype=float),
        )
        injected = {int(g): [[float(x) for x in row] for row in v] for g, v in state.get("injected", {}).items()}
        es.injected = injected
        asked = state.get("asked")
        if asked is not None and len(asked) != len(state["history"]):
            raise ValueError(f"CMA-ES state is inconsistent: {len(asked)} batches asked, {len(state['history'])} told")
        es.asked = None if asked is None else []
        drift = 0.0
        for g, f in enumerate(state["history"]):
            if g in injected:
                es._inject(np.array(injected[g], dtype=float))
            if asked is not None and es.asked is not None:
                drift = max(drift, es.adopt(np.array(asked[g], dtype=float)))
                es.asked.append(to_list(es.ask()))
            es._tell(np.array(f, dtype=float))
            es.history.append([float(v) for v in f])
        if drift > 0.0:
            log.warning("CMA-ES replay: this machine's asks differ from the stored batches by up to %.3g per gene; the stored ones were told", drift)
        if es.generation in injected:
            es._inject(np.array(injected[es.generation], dtype=float))
        if es.generation != int(state["generation"]):
            raise ValueError("CMA-ES state is inconsistent: history length != generation")
        return es
