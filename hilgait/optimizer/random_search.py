"""Random search: every generation is ``pop`` uniform samples of [0, 1]^n (the baseline)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from hilgait.optimizer.base import budget_stop, check_adopt, check_inject, check_state, check_tell, rng_from_state, rng_state, to_list


class RandomSearch:
    kind = "random"
    accepts_infeasible = False  # a failed genome is told the score of a standing robot

    def __init__(self, dim: int, rng: np.random.Generator, pop: int = 256, generations: int = 50) -> None:
        if pop < 1 or generations < 1:
            raise ValueError(f"pop and generations must be >= 1, got {pop}, {generations}")
        self.dim, self.pop, self.generations, self.rng = dim, pop, generations, rng
        self.generation = 0
        self.population = rng.random((pop, dim))

    def ask(self) -> np.ndarray:
        return self.population.copy()

    def inject(self, genomes: Sequence[Sequence[float]]) -> None:
        """The genomes replace the first of the next random samples."""
        g = check_inject(genomes, self.dim, self.pop)
        self.population[: len(g)] = g

    def adopt(self, genomes: np.ndarray) -> float:
        """The journaled batch becomes the population to tell (it is what was walked); returns the drift."""
        self.population, drift = check_adopt(self.population, genomes)
        return drift

    def tell(self, genomes: np.ndarray, fitnesses: np.ndarray) -> None:
        check_tell(self.population, genomes, fitnesses)
        self.population = self.rng.random((self.pop, self.dim))
        self.generation += 1

    def stop(self) -> list[str]:
        return budget_stop(self.generation, self.generations)

    def state(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "dim": self.dim,
            "pop": self.pop,
            "generations": self.generations,
            "generation": self.generation,
            "population": to_list(self.population),
            "rng": rng_state(self.rng),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> RandomSearch:
        check_state(state, cls.kind)
        rs = cls.__new__(cls)
        rs.dim, rs.pop, rs.generations = int(state["dim"]), int(state["pop"]), int(state["generations"])
        rs.generation = int(state["generation"])
        rs.population = np.array(state["population"], dtype=float).reshape(rs.pop, rs.dim)
        rs.rng = rng_from_state(state["rng"])
        return rs
