"""A prior for Bayesian optimization: a candidate set of genomes with a predicted fitness each.

As in Intelligent Trial and Error (Cully et al., Nature 2015), the prior is a
map computed before the session (here: the twin walks ``m`` genomes, e.g.
2,000), and the GP models the robot's residual from it,
``y(x) - prior(x)``. The acquisition searches this set, so the session never
waits on the twin. It is plain data (two arrays and a label) with a SHA-256
digest, so it is stored with the optimizer's JSON state and resume is exact.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Prior:
    """``genomes`` (m, dim) in [0, 1] and ``mean`` (m,), the predicted fitness of each (higher is better)."""

    genomes: np.ndarray
    mean: np.ndarray
    source: str = ""  # what made it, e.g. "twin active default.toml": for reports, not for the math
    digest: str = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        g = np.ascontiguousarray(self.genomes, dtype=float)
        f = np.ascontiguousarray(self.mean, dtype=float).reshape(-1)
        if g.ndim != 2 or g.shape[0] < 1 or g.shape[0] != f.shape[0]:
            raise ValueError(f"a prior needs genomes of shape (m, dim) and one mean each, got {g.shape} and {f.shape}")
        if not np.isfinite(g).all() or g.min() < 0.0 or g.max() > 1.0:
            raise ValueError("prior genomes must be finite and in [0, 1]")
        if not np.isfinite(f).all():
            raise ValueError("prior means must be finite: drop the candidates the twin could not walk, or give them its worst fitness")
        g.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "genomes", g)
        object.__setattr__(self, "mean", f)
        object.__setattr__(self, "digest", prior_digest(g, f))

    @property
    def dim(self) -> int:
        return int(self.genomes.shape[1])

    def __len__(self) -> int:
        return int(self.genomes.shape[0])

    def at(self, x: np.ndarray) -> np.ndarray:
        """The prior mean at genomes ``x`` (n, dim): the mean of the nearest candidate (exact for candidates)."""
        return self.mean[nearest(self.genomes, np.asarray(x, dtype=float).reshape(-1, self.dim))]

    def to_json(self, arrays: bool = True) -> dict[str, Any]:
        """JSON-able; ``arrays=False`` keeps only the digest (the arrays are then stored elsewhere)."""
        out: dict[str, Any] = {"digest": self.digest, "m": len(self), "dim": self.dim, "source": self.source}
        if arrays:
            out["genomes"] = self.genomes.tolist()
            out["mean"] = self.mean.tolist()
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Prior:
        genomes = np.array(data["genomes"], dtype=float).reshape(int(data["m"]), int(data["dim"]))
        prior = cls(genomes, np.array(data["mean"], dtype=float), str(data.get("source", "")))
        if "digest" in data and data["digest"] != prior.digest:
            raise ValueError("prior arrays do not match their digest")
        return prior


def prior_digest(genomes: np.ndarray, mean: np.ndarray) -> str:
    """SHA-256 over the shape and the float64 bytes (little-endian, C order) of both arrays."""
    h = hashlib.sha256(f"{genomes.shape[0]}x{genomes.shape[1]}".encode())
    h.update(np.ascontiguousarray(genomes, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mean, dtype="<f8").tobytes())
    return h.hexdigest()


def sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances (len(a), len(b)): ||a||^2 + ||b||^2 - 2 a.b, clipped at 0."""
    d = (a * a).sum(axis=1)[:, None] + (b * b).sum(axis=1)[None, :] - 2.0 * a @ b.T
    return np.maximum(d, 0.0)


def nearest(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index of the nearest row of ``points`` for each row of ``x``."""
    return np.argmin(sq_dist(x, points), axis=1)
