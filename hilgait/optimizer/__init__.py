"""Ask/tell optimizers: the paper's GA, CMA-ES (pycma) and random search.

``make_optimizer(kind, dim, seed, ...)`` builds one from settings;
``restore(state)`` rebuilds any of them exactly from its JSON ``state()``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.optimizer.base import Optimizer
from hilgait.optimizer.cmaes import CMAES
from hilgait.optimizer.ga import PaperGA
from hilgait.optimizer.random_search import RandomSearch

OPTIMIZERS = ("ga", "cmaes", "random")
_CLASSES = {"ga": PaperGA, "cmaes": CMAES, "random": RandomSearch}


def make_optimizer(kind: str, dim: int, seed: int, pop: int, generations: int, mutation: float = 0.5, sigma0: float = 0.25) -> Optimizer:
    """A fresh optimizer seeded with ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    try:  # the budget is the user's (flags, a config): an impossible one is a UserError, not a bug
        if kind == "ga":
            return PaperGA(dim, rng, pop=pop, generations=generations, mutation=mutation)
        if kind == "cmaes":
            return CMAES(dim, rng, pop=pop, generations=generations, sigma0=sigma0)
        if kind == "random":
            return RandomSearch(dim, rng, pop=pop, generations=generations)
    except ValueError as exc:
        raise UserError(str(exc), "choose a larger --pop (pop in a config's [session])") from None
    raise ValueError(f"unknown optimizer {kind!r}: choose one of {', '.join(OPTIMIZERS)}")  # settings check the kind first: a caller's bug


def restore(state: dict[str, Any]) -> Optimizer:
    """The optimizer a ``state()`` dict came from, exactly (same next ``ask``)."""
    kind = state.get("kind") if isinstance(state, dict) else None
    if kind not in _CLASSES:
        raise UserError(
            f"optimizer state has unknown kind {kind!r}: expected one of {', '.join(OPTIMIZERS)}",
            "the journal was written by another hilgait: open it with that version",
        )
    return _CLASSES[kind].from_state(state)


__all__ = ["CMAES", "OPTIMIZERS", "Optimizer", "PaperGA", "RandomSearch", "make_optimizer", "restore"]
