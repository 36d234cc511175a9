"""The paper's genetic algorithm (Sec. 3.5, Table 2), ask/tell.

Population N (paper: 256), random initialization in [0, 1]^n. From an
evaluated generation the next one is, in this order:

- 1 elite: the absolute best of the evaluated generation, unchanged;
- N - 3q - 1 parents (q = N // 4): fitness-proportionate picks from the
  remaining N - 1 solutions, mutated;
- q children: PMX recombination of two fitness-proportionate parents, mutated;
- q random solutions, uniform in [0, 1]^n, not mutated;
- q novel solutions: the q most novel of the evaluated generation, mutated.

Mutation (uniform): each gene, with probability p (paper: 0.3, 0.5, 0.7),
gets a delta drawn uniformly from [-p^2, p^2); then genes are clamped to [0, 1].

Readings the paper left open (also in docs/optimizer.md):

- The elite takes one slot of the parents' quarter, so the four quarters plus
  the elite sum to N; when N is not a multiple of 4 the parents get the rest.
  The elite is re-evaluated in the next generation (every member is evaluated,
  N x generations evaluations in all, 12,800 for the paper).
- Fitness-proportionate selection with negative fitness: weights
  w_i = f_i - min(f), i.e. shifted so the worst has weight 0; if all weights
  are 0 (equal fitness) selection is uniform. Picks are with replacement.
- PMX on real-valued genes: PMX copies a segment [a, b) of parent 1 and fills
  the rest from parent 2, repairing duplicates through the segment's mapping.
  Real-valued genes need no uniqueness, so the repair never fires and PMX
  reduces to two-point crossover: child = parent 2 with genes [a, b) of parent
  1, cut points a < b drawn uniformly from 0..n. One child per pair.
- Novelty of a solution: its mean Euclidean distance (in gene space) to all
  other members of the evaluated generation; the q highest are taken (ties by
  index), so novelty prefers the most distant.
- The first generation is N random solutions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hilgait.optimizer.base import budget_stop, check_adopt, check_inject, check_state, check_tell, rng_from_state, rng_state, to_list

ORIGINS = ("random", "elite", "parent", "child", "novelty")


def quarter_counts(pop: int) -> dict[str, int]:
    """Composition of a next generation of ``pop``: elite, parent, child, random, novelty."""
    q = pop // 4
    return {"elite": 1, "parent": pop - 3 * q - 1, "child": q, "random": q, "novelty": q}


def mutate(genomes: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform mutation: with probability p per gene add U[-p^2, p^2), then clamp to [0, 1]."""
    mask = rng.random(genomes.shape) < p
    delta = rng.uniform(-p * p, p * p, size=genomes.shape)
    return np.clip(genomes + np.where(mask, delta, 0.0), 0.0, 1.0)


def proportionate_weights(fitness: np.ndarray) -> np.ndarray:
    """Selection probabilities p_i = (f_i - min f) / sum_j (f_j - min f); uniform if all equal."""
    w = np.asarray(fitness, dtype=float) - np.min(fitness)
    total = w.sum()
    return w / total if total > 0 else np.full(len(w), 1.0 / len(w))


def select_proportionate(fitness: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``k`` fitness-proportionate picks (roulette wheel, with replacement)."""
    if k == 0:
        return np.zeros(0, dtype=int)
    return rng.choice(len(fitness), size=k, replace=True, p=proportionate_weights(fitness))


def pmx(parent1: np.ndarray, parent2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """PMX on real genes = two-point crossover: parent 2 with genes [a, b) taken from parent 1."""
    a, b = np.sort(rng.choice(len(parent1) + 1, size=2, replace=False))
    child = parent2.copy()
    child[a:b] = parent1[a:b]
    return child


def novelty(genomes: np.ndarray) -> np.ndarray:
    """Mean Euclidean distance of each genome to all the others: nov_i = sum_j ||x_i - x_j|| / (N - 1)."""
    d = np.sqrt(((genomes[:, None, :] - genomes[None, :, :]) ** 2).sum(axis=2))
    return d.sum(axis=1) / max(len(genomes) - 1, 1)


def most_novel(genomes: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` most novel genomes (highest first, ties by index)."""
    return np.argsort(-novelty(genomes), kind="stable")[:k]


class PaperGA:
    """The paper's GA; see the module docstring for the algorithm and its readings."""

    kind = "ga"
    accepts_infeasible = False  # a failed genome is told the score of a standing robot

    def __init__(self, dim: int, rng: np.random.Generator, pop: int = 256, generations: int = 50, mutation: float = 0.5) -> None:
        if pop < 4:
            raise ValueError(f"GA population must be >= 4 (one per quarter), got {pop}")
        if generations < 1:
            raise ValueError(f"generations must be >= 1, got {generations}")
        if not 0.0 <= mutation <= 1.0:
            raise ValueError(f"mutation probability must be in [0, 1], got {mutation}")
        self.dim, self.pop, self.generations, self.mutation = dim, pop, generations, mutation
        self.rng = rng
        self.generation = 0
        self.population = rng.random((pop, dim))
        self.origins = ["random"] * pop

    def ask(self) -> np.ndarray:
        return self.population.copy()

    def inject(self, genomes: Sequence[Sequence[float]]) -> None:
        """The genomes replace the first slots of the population to be evaluated next (generation 0 for a warm start)."""
        g = check_inject(genomes, self.dim, self.pop)
        self.population[: len(g)] = g
        self.origins[: len(g)] = ["injected"] * len(g)

    def adopt(self, genomes: np.ndarray) -> float:
        """The journaled batch becomes the population to tell (it is what was walked); returns the drift."""
        self.population, drift = check_adopt(self.population, genomes)
        return drift

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        f = check_tell(self.population, genomes, fitnesses)
        x, p, rng, counts = self.population, self.mutation, self.rng, quarter_counts(self.pop)
        best = int(np.argmax(f))
        rest = np.delete(np.arange(self.pop), best)
        parents = x[rest[select_proportionate(f[rest], counts["parent"], rng)]]
        pairs = select_proportionate(f, 2 * counts["child"], rng).reshape(-1, 2)
        children = np.array([pmx(x[i], x[j], rng) for i, j in pairs]).reshape(-1, self.dim)
        randoms = rng.random((counts["random"], self.dim))
        novel = x[most_novel(x, counts["novelty"])]
        self.population = np.vstack([x[best : best + 1], mutate(parents, p, rng), mutate(children, p, rng), randoms, mutate(novel, p, rng)])
        self.origins = [name for name in ("elite", "parent", "child", "random", "novelty") for _ in range(counts[name])]
        self.generation += 1

    def stop(self) -> list[str]:
        return budget_stop(self.generation, self.generations)

    def state(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "dim": self.dim,
            "pop": self.pop,
            "generations": self.generations,
            "mutation": self.mutation,
            "generation": self.generation,
            "population": to_list(self.population),
            "origins": list(self.origins),
            "rng": rng_state(self.rng),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> PaperGA:
        check_state(state, cls.kind)
        ga = cls.__new__(cls)
        ga.dim, ga.pop, ga.generations = int(state["dim"]), int(state["pop"]), int(state["generations"])
        ga.mutation, ga.generation = float(state["mutation"]), int(state["generation"])
        ga.population = np.array(state["population"], dtype=float).reshape(ga.pop, ga.dim)
        ga.origins = list(state["origins"])
        ga.rng = rng_from_state(state["rng"])
        return ga
