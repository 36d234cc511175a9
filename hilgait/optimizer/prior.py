"""A prior for Bayesian optimization: a candidate set of genomes with a predicted fitness each.

As in Intelligent Trial and Error (Cully et al., Nature 2015), the prior is a
map computed before the session (here: the twin walks ``m`` genomes, e.g.
2,000), and the GP models the robot's residual from it,
``y(x) - prior(x)``. The acquisition searches this set, so the session never
waits on the twin. It is plain data (two arrays and a label) with a SHA-256
digest, so it is stored with the optimizer's JSON state and resume is exact.

An ensemble twin's prior also has ``std``, the members' spread at each
candidate: its mean is the members' mean, and bo adds the spread to the GP's
kernel (``gp.SpreadKernel``). A prior without it (a single twin)
is digested, stored and used with no spread term.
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
    std: np.ndarray | None = None  # (m,) an ensemble's spread (members' std) at each candidate; None: one twin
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
        sd = None if self.std is None else np.ascontiguousarray(self.std, dtype=float).reshape(-1)
        if sd is not None and (sd.shape != f.shape or not np.isfinite(sd).all() or sd.min(initial=0.0) < 0.0):
            raise ValueError(f"a prior's std needs one finite value >= 0 per candidate, got {sd.shape}")
        for a in (g, f) if sd is None else (g, f, sd):
            a.setflags(write=False)
        object.__setattr__(self, "genomes", g)
        object.__setattr__(self, "mean", f)
        object.__setattr__(self, "std", sd)
        object.__setattr__(self, "digest", prior_digest(g, f, sd))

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
            if self.std is not None:
                out["std"] = self.std.tolist()
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Prior:
        genomes = np.array(data["genomes"], dtype=float).reshape(int(data["m"]), int(data["dim"]))
        std = np.array(data["std"], dtype=float) if "std" in data else None
        prior = cls(genomes, np.array(data["mean"], dtype=float), str(data.get("source", "")), std)
        if "digest" in data and data["digest"] != prior.digest:
            raise ValueError("prior arrays do not match their digest")
        return prior


def prior_digest(genomes: np.ndarray, mean: np.ndarray, std: np.ndarray | None = None) -> str:
    """SHA-256 over the shape and the float64 bytes (little-endian, C order) of the arrays (``std`` only when given)."""
    h = hashlib.sha256(f"{genomes.shape[0]}x{genomes.shape[1]}".encode())
    h.update(np.ascontiguousarray(genomes, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mean, dtype="<f8").tobytes())
    if std is not None:
        h.update(b"std")
        h.update(np.ascontiguousarray(std, dtype="<f8").tobytes())
    return h.hexdigest()


def sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances (len(a), len(b)): ||a||^2 + ||b||^2 - 2 a.b, clipped at 0."""
    d = (a * a).sum(axis=1)[:, None] + (b * b).sum(axis=1)[None, :] - 2.0 * a @ b.T
    return np.maximum(d, 0.0)


def nearest(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index of the nearest row of ``points`` for each row of ``x``."""
    return np.argmin(sq_dist(x, points), axis=1)
