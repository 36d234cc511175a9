"""Initial designs: where an optimizer walks before it has a model (a Latin hypercube; with a twin's prior, its best
gaits spread apart and a few it rates lower)."""

from __future__ import annotations

import math

import numpy as np

from hilgait.optimizer.prior import Prior, sq_dist

DESIGN_SPREAD = 0.1  # prior design: min distance between picks, per sqrt(gene)


def latin_hypercube(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """n points, one per 1/n stratum in every gene: x_ij = (pi_j(i) + u_ij) / n."""
    strata = rng.permuted(np.tile(np.arange(n), (dim, 1)), axis=1).T
    return (strata + rng.random((n, dim))) / n


def spread_top(genomes: np.ndarray, score: np.ndarray, k: int, min_dist: float) -> np.ndarray:
    """Indices of k high scorers, greedily, each >= min_dist from those taken (then the best of the rest)."""
    order = np.argsort(-score, kind="stable")
    taken: list[int] = []
    for i in order:
        if len(taken) == k:
            break
        if not taken or sq_dist(genomes[i : i + 1], genomes[taken]).min() >= min_dist**2:
            taken.append(int(i))
    chosen = set(taken)
    rest = [int(i) for i in order if int(i) not in chosen]
    return np.array(taken + rest[: k - len(taken)], dtype=int)


def prior_design(prior: Prior, n: int, learn_weight: bool = True) -> np.ndarray:
    """The initial design with a prior: its best ceil(n/2) candidates, each >= ``DESIGN_SPREAD * sqrt(dim)`` from the
    others (ITE's first trial is the map's best), then the candidates at n/2 evenly spaced ranks of the rest, so the
    first batch already walks gaits the prior rates differently (else the weight is not identifiable: every walked
    gait has the prior's top value). ``learn_weight=False``: the n best (a state saved without a learned weight resumes with this design)."""
    spread = DESIGN_SPREAD * math.sqrt(prior.dim)
    if not learn_weight:
        return prior.genomes[spread_top(prior.genomes, prior.mean, n, spread)].copy()
    top = spread_top(prior.genomes, prior.mean, (n + 1) // 2, spread)
    taken = set(top.tolist())
    rest = np.array([i for i in np.argsort(-prior.mean, kind="stable") if int(i) not in taken], dtype=int)
    k = n - len(top)
    ranks = rest[np.round(np.arange(1, k + 1) * (len(rest) - 1) / (k + 1)).astype(int)] if k and len(rest) else np.empty(0, dtype=int)
    return prior.genomes[np.concatenate([top, ranks])].copy()


def default_initial(dim: int, pop: int, budget: int, prior: bool) -> int:
    """One batch with a prior; else max(2 dim, pop) rounded up to whole batches, <= half the budget, >= one batch."""
    if prior:
        return min(pop, budget)
    n = math.ceil(max(2 * dim, pop) / pop) * pop
    return min(n, max(pop, budget // 2 // pop * pop), budget)
