"""Optuna's TPE and CMA-ES samplers behind the ask/tell ``Optimizer`` interface (optional: ``pip install 'hilgait[optuna]'``).

Optuna is the optimizer a user would most likely pick instead of ours, so it is
here to be measured side by side (``hilgait compare``), used as Optuna ships it:

* ``optuna-tpe``: ``TPESampler(multivariate=True, constant_liar=True)``, Optuna's
  defaults otherwise (the first 10 trials are random, ``n_startup_trials``).
  The constant liar makes a batch of ``pop`` pending trials spread out.
* ``optuna-cmaes``: ``CmaEsSampler(popsize=pop)`` (needs the ``cmaes`` package),
  so one generation here is one CMA-ES generation; Optuna's defaults otherwise:
  the mean starts at the cube's centre, sigma0 = 1/6 of the side (hilgait's
  ``sigma0`` setting is for the pycma ``cmaes`` only). The first generation is
  random: Optuna infers the search space from finished trials.

Genes ``g0..g{n-1}`` are ``suggest_float`` in [0, 1]; the study maximizes. One
``ask()`` is ``pop`` trials asked one after the other (each suggested before
the next is asked, so the constant liar sees it) and left pending in the study
until ``tell``. ``inject`` is ``study.enqueue_trial``: the genomes are the first
trials of the next ask. The sampler's seed is one int drawn from the injected
Generator; Optuna's own logger is set to WARNING and its ExperimentalWarnings
are silenced around the sampler's construction only.

**Failed trials.** ``tell`` takes NaN as "this genome failed for reasons of
its own" (infeasible; ``accepts_infeasible = True``, as bo): that trial is told
``TrialState.FAIL``, which both samplers leave out of their model. Infinite
fitness is refused (``base.check_tell``).

**Exact resume by replay.** An Optuna study lives in Python objects (in-memory
storage, samplers' random states, CMA-ES pickled into trial attributes), not in
JSON. ``state()`` holds the seed, the settings, Optuna's version and the whole
history: the genomes asked in each generation, the values told (``None`` for a
failed trial) and the genomes injected before each generation's ask.
``from_state`` replays it on a fresh study with the same seed (inject, ask,
tell, generation by generation); the stored genomes are what was walked, so
they are told (``adopt``). A replayed ask may differ from them in its last
bits on another machine (numpy's kernels are chosen by CPU): up to
``REPLAY_TOLERANCE`` per gene that is logged and the replay goes on (the
study's trials keep the replayed values, a float's noise from the walked
ones); beyond it the sampler is not the one that wrote the state (another
Optuna samples otherwise), a ``ValueError`` naming both versions. Replay re-runs the sampler, so restoring
costs as much sampler time as the run so far (docs/optimizer.md has the
numbers); the state grows by ``pop * dim`` floats a generation.
"""

from __future__ import annotations

import importlib
import logging
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.optimizer.base import budget_stop, check_adopt, check_inject, check_state, check_tell, to_list

# An optional extra, imported by ``require_optuna`` when the first of these optimizers is built (Optuna and the cmaes
# package pull in scipy.stats: ~1 s of CPU at every start of a process that never uses them); None: not installed.
_LATER = "not imported yet"
optuna: Any = _LATER
cmaes: Any = _LATER  # optuna-cmaes: Optuna's CmaEsSampler imports it only at its first relative sample, so check here

KINDS = ("optuna-tpe", "optuna-cmaes")
# Largest per-gene difference between a replayed ask and the stored batch that is a float's noise (another CPU's
# kernels: ~1e-16), not another sampler (another Optuna's samples differ by ~0.1).
REPLAY_TOLERANCE = 1e-9
log = logging.getLogger(__name__)
INSTALL = "pip install 'hilgait[optuna]'"


def require_optuna(kind: str) -> None:
    """A UserError (with the install line) unless Optuna and, for ``optuna-cmaes``, the ``cmaes`` package import."""
    global optuna, cmaes
    if optuna is _LATER:
        optuna = _import("optuna")
    if kind == "optuna-cmaes" and cmaes is _LATER:
        cmaes = _import("cmaes")
    missing = "optuna" if optuna is None else "cmaes" if kind == "optuna-cmaes" and cmaes is None else None
    if missing is not None:
        raise UserError(f"--optimizer {kind} needs the {missing} package, which is not installed", f"install it: {INSTALL}")


def _import(name: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


class OptunaOptimizer:
    """An Optuna study (TPE or CMA-ES sampler) maximizing fitness over [0, 1]^dim, resumable from JSON by replay."""

    accepts_infeasible = True  # a NaN fitness is told as TrialState.FAIL

    def __init__(self, kind: str, dim: int, rng_or_seed: np.random.Generator | int, pop: int, generations: int) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown Optuna optimizer {kind!r}: choose one of {', '.join(KINDS)}")
        require_optuna(kind)
        if generations < 1:
            raise ValueError(f"generations must be >= 1, got {generations}")
        if pop < (2 if kind == "optuna-cmaes" else 1):
            raise ValueError(f"{'CMA-ES population must be >= 2' if kind == 'optuna-cmaes' else 'pop must be >= 1'}, got {pop}")
        if dim < (2 if kind == "optuna-cmaes" else 1):
            raise ValueError(f"{kind} needs at least {2 if kind == 'optuna-cmaes' else 1} genes, got {dim}")
        self.kind, self.dim, self.pop, self.generations = kind, int(dim), int(pop), int(generations)
        self.seed = int(rng_or_seed.integers(2**32 - 1)) if isinstance(rng_or_seed, np.random.Generator) else int(rng_or_seed)
        self.generation = 0
        self.asked: list[list[list[float]]] = []  # per told generation: its genomes
        self.told: list[list[float | None]] = []  # per told generation: the values (None = failed, NaN told)
        self.injected: dict[int, list[list[float]]] = {}  # generation -> genomes injected before its ask
        self._names = [f"g{i}" for i in range(self.dim)]
        optuna.logging.set_verbosity(logging.WARNING)  # Optuna's own logger: no line per trial
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            if kind == "optuna-tpe":
                sampler: Any = optuna.samplers.TPESampler(seed=self.seed, multivariate=True, constant_liar=True)
            else:
                sampler = optuna.samplers.CmaEsSampler(seed=self.seed, popsize=self.pop, warn_independent_sampling=False)
        self._study = optuna.create_study(direction="maximize", sampler=sampler)
        self._trials: list[Any] = []  # the pending ask's trials
        self._pending: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        if self._pending is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                self._trials, rows = [], []
                for _ in range(self.pop):  # each trial suggested before the next is asked: the constant liar sees it
                    trial = self._study.ask()
                    rows.append([trial.suggest_float(name, 0.0, 1.0) for name in self._names])
                    self._trials.append(trial)
            self._pending = np.array(rows, dtype=float)
        return self._pending.copy()

    def inject(self, genomes: Sequence[Sequence[float]]) -> None:
        """The genomes become the first trials of the next ask, exactly (``study.enqueue_trial``)."""
        if self._pending is not None:
            raise ValueError("inject() must come before this generation's ask()")
        g = check_inject(genomes, self.dim, self.pop - len(self.injected.get(self.generation, [])))
        self.injected.setdefault(self.generation, []).extend(to_list(g))
        self._enqueue(g)

    def _enqueue(self, g: np.ndarray) -> None:
        for row in g:
            self._study.enqueue_trial({name: float(x) for name, x in zip(self._names, row)})

    def adopt(self, genomes: np.ndarray) -> float:
        """The journaled batch replaces the recomputed ask until ``tell``; returns the largest per-gene drift."""
        self._pending, drift = check_adopt(self.ask(), genomes)
        return drift

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        """The asked genomes and one fitness each (higher is better); NaN marks a failed genome (TrialState.FAIL)."""
        asked = self.ask()
        f = np.asarray(fitnesses, dtype=float)
        check_tell(asked, genomes, np.where(np.isnan(f), 0.0, f))  # NaN is allowed here, inf and the rest are refused
        values: list[float | None] = [None if np.isnan(v) else float(v) for v in f]
        self._tell(values)
        self.asked.append(to_list(asked))
        self.told.append(values)

    def _tell(self, values: list[float | None]) -> None:
        for trial, v in zip(self._trials, values):
            if v is None:
                self._study.tell(trial, state=optuna.trial.TrialState.FAIL)
            else:
                self._study.tell(trial, v)
        self._trials, self._pending = [], None
        self.generation += 1

    def stop(self) -> list[str]:
        return budget_stop(self.generation, self.generations)

    def state(self) -> dict[str, Any]:
        state: dict[str, Any] = {
            "kind": self.kind,
            "dim": self.dim,
            "pop": self.pop,
            "generations": self.generations,
            "seed": self.seed,
            "optuna": optuna.__version__,  # provenance: the version whose sampling the replay must reproduce
            "asked": [[list(g) for g in gen] for gen in self.asked],
            "told": [list(v) for v in self.told],
            "generation": self.generation,
        }
        if self.injected:
            state["injected"] = {str(g): [list(x) for x in v] for g, v in self.injected.items()}
        return state

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> OptunaOptimizer:
        """A fresh seeded study with the history replayed; each replayed ask must equal the stored one."""
        kind = state.get("kind") if isinstance(state, dict) else None
        if kind not in KINDS:
            check_state(state, KINDS[0])  # raises, naming the state's kind
        opt = cls(str(kind), int(state["dim"]), int(state["seed"]), int(state["pop"]), int(state["generations"]))
        injected = {int(g): [[float(x) for x in row] for row in v] for g, v in state.get("injected", {}).items()}
        asked, told = state["asked"], state["told"]
        if len(asked) != len(told) or len(told) != int(state["generation"]):
            raise ValueError(f"{kind} state is inconsistent: {len(asked)} asked, {len(told)} told, generation {state['generation']}")
        opt.injected = injected
        for g, (genomes, values) in enumerate(zip(asked, told)):
            if g in injected:
                opt._enqueue(np.array(injected[g], dtype=float))
            drift = opt.adopt(np.array(genomes, dtype=float))
            if drift > REPLAY_TOLERANCE:
                raise ValueError(
                    f"{kind} state does not replay: Optuna {optuna.__version__} asks other genomes at generation {g + 1} (by up to {drift:.3g}"
                    f" per gene) than Optuna {state.get('optuna', '?')} that wrote the state; resume with that version of Optuna"
                )
            if drift > 0.0:
                log.warning("%s replay: generation %d asks differ from the stored batch by %.3g per gene; the stored one was told", kind, g + 1, drift)
            told_values = [None if v is None else float(v) for v in values]
            opt.asked.append(to_list(opt.ask()))
            opt._tell(told_values)
            opt.told.append(told_values)
        if opt.generation in injected:
            opt._enqueue(np.array(injected[opt.generation], dtype=float))
        return opt
