"""Ask/tell optimizers: the paper's GA, CMA-ES (pycma), random search, Bayesian optimization and Optuna's TPE and CMA-ES (optional).

``make_optimizer(kind, dim, seed, ...)`` builds one from settings;
``restore(state)`` rebuilds any of them exactly from its JSON ``state()``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.optimizer.base import Optimizer
from hilgait.optimizer.bo import BayesOpt
from hilgait.optimizer.cmaes import CMAES
from hilgait.optimizer.ga import PaperGA
from hilgait.optimizer.optuna_samplers import KINDS as OPTUNA_KINDS
from hilgait.optimizer.optuna_samplers import OptunaOptimizer
from hilgait.optimizer.prior import Prior
from hilgait.optimizer.random_search import RandomSearch

OPTIMIZERS = ("ga", "cmaes", "random", "bo", *OPTUNA_KINDS)  # optuna-*: only with the optuna extra installed (else a UserError)
_CLASSES: dict[str, type[PaperGA] | type[CMAES] | type[RandomSearch] | type[BayesOpt] | type[OptunaOptimizer]] = {
    "ga": PaperGA, "cmaes": CMAES, "random": RandomSearch, "bo": BayesOpt, **dict.fromkeys(OPTUNA_KINDS, OptunaOptimizer),
}


def make_optimizer(
    kind: str,
    dim: int,
    seed: int,
    pop: int,
    generations: int,
    mutation: float = 0.5,
    sigma0: float = 0.25,
    *,
    initial: int | None = None,
    budget: int | None = None,
    prior: Prior | None = None,
) -> Optimizer:
    """A fresh optimizer seeded with ``numpy.random.default_rng(seed)``.

    For ``bo``, ``pop`` is the batch size; ``budget`` (trials, default ``pop * generations``),
    ``initial`` (the initial design's size) and ``prior`` (a ``Prior``) are bo settings (an
    impossible one is a ``UserError``) and a ``ValueError`` for the other kinds.
    """
    rng = np.random.default_rng(seed)
    if kind == "bo":
        try:
            return BayesOpt(dim, rng, pop=pop, generations=generations, budget=budget, initial=initial, prior=prior)
        except ValueError as exc:
            raise UserError(str(exc), "the trial budget must hold --pop and the initial design (--initial), and a prior must match the genome") from None
    given = [name for name, v in (("initial", initial), ("budget", budget), ("prior", prior)) if v is not None]
    if given and kind in _CLASSES:
        raise ValueError(f"{', '.join(given)}: only for the bo optimizer, not {kind!r}")
    try:  # the budget is the user's (flags, a config): an impossible one is a UserError, not a bug
        if kind == "ga":
            return PaperGA(dim, rng, pop=pop, generations=generations, mutation=mutation)
        if kind == "cmaes":
            return CMAES(dim, rng, pop=pop, generations=generations, sigma0=sigma0)
        if kind == "random":
            return RandomSearch(dim, rng, pop=pop, generations=generations)
        if kind in OPTUNA_KINDS:  # Optuna missing: a UserError naming the install line
            return OptunaOptimizer(kind, dim, rng, pop=pop, generations=generations)
    except ValueError as exc:
        raise UserError(str(exc), "choose a larger --pop (pop in a config's [session])") from None
    raise ValueError(f"unknown optimizer {kind!r}: choose one of {', '.join(OPTIMIZERS)}")  # settings check the kind first: a caller's bug


def restore(state: dict[str, Any], prior: Prior | None = None) -> Optimizer:
    """The optimizer a ``state()`` dict came from, exactly (same next ``ask``).

    ``prior``: only for a bo state saved with ``state(prior_arrays=False)`` (its digest must match).
    """
    kind = state.get("kind") if isinstance(state, dict) else None
    if kind not in _CLASSES:
        raise UserError(
            f"optimizer state has unknown kind {kind!r}: expected one of {', '.join(OPTIMIZERS)}",
            "the journal was written by another hilgait: open it with that version",
        )
    if kind == "bo":
        return BayesOpt.from_state(state, prior=prior)
    if prior is not None:
        raise ValueError(f"a prior is only for a bo state, not {kind!r}")
    return _CLASSES[kind].from_state(state)


__all__ = ["CMAES", "OPTIMIZERS", "BayesOpt", "Optimizer", "OptunaOptimizer", "PaperGA", "Prior", "RandomSearch", "make_optimizer", "restore"]
