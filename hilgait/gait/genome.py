"""Genome <-> Table 1 gait parameters.

A genome is a vector in [0, 1]^n (n = 6 spline genes, + 3 ankle genes for the
active morphology), in Table 1's order. Decoding maps gene g to
``low + g * (high - low)`` in SI units. As in the paper, out-of-range genes
are clamped to [0, 1]; a genome of the wrong length or with NaN/inf is an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hilgait.errors import UserError
from hilgait.morphology import Morphology


class GenomeError(UserError):
    """A genome the user typed (``--genome``) that is not numbers, has the wrong length or holds NaN/inf."""


@dataclass(frozen=True)
class Gene:
    name: str
    low: float  # SI units (m, rad, rad/s, fraction)
    high: float
    unit: str  # the unit Table 1 states it in, for display

    def decode(self, g: float) -> float:
        return self.low + g * (self.high - self.low)


MM = 1e-3
SPLINE_GENES: tuple[Gene, ...] = (
    Gene("touch_down_x", 0 * MM, 235 * MM, "mm"),
    Gene("touch_down_control_x", 0 * MM, 235 * MM, "mm"),
    Gene("touch_down_control_y", 285 * MM, 325 * MM, "mm"),
    Gene("lift_off_x", -235 * MM, 0 * MM, "mm"),
    Gene("lift_off_control_x", -325 * MM, 0 * MM, "mm"),
    Gene("lift_off_control_y", 285 * MM, 325 * MM, "mm"),
)
ANKLE_GENES: tuple[Gene, ...] = (
    Gene("ankle_extension_amount", 0.0, math.radians(90.0), "deg"),
    Gene("ankle_extension_speed", 0.0, math.radians(270.0), "deg/s"),
    Gene("ankle_extension_offset", 0.0, 1.0, "%"),
)


def genes(morph: Morphology) -> tuple[Gene, ...]:
    """The genes of a morphology: only the active ankle is driven by genes."""
    return SPLINE_GENES + (ANKLE_GENES if morph.ankle_driven else ())


def genome_length(morph: Morphology) -> int:
    return len(genes(morph))


@dataclass(frozen=True)
class GaitParams:
    """Table 1 in SI units. Foot points are (x forward, y down) from the hip, m."""

    touch_down_x: float
    touch_down_control_x: float
    touch_down_control_y: float
    lift_off_x: float
    lift_off_control_x: float
    lift_off_control_y: float
    ankle_extension_amount: float = 0.0  # rad
    ankle_extension_speed: float = 0.0  # rad/s, mean extension rate up to the peak
    ankle_extension_offset: float = 0.0  # fraction of the lift state before the kick starts


def check_genome(genome: object, morph: Morphology) -> np.ndarray:
    """Validate a genome and clamp it to [0, 1], as the paper does.

    Raises ValueError on the wrong length or non-finite values, naming both.
    """
    g = np.asarray(genome, dtype=float)
    n = genome_length(morph)
    if g.ndim != 1 or g.shape[0] != n:
        raise ValueError(
            f"genome for morphology {morph.name!r} must be {n} numbers in [0, 1] "
            f"({', '.join(x.name for x in genes(morph))}); got {g.size} number{'s' if g.size != 1 else ''}"
        )
    bad = ~np.isfinite(g)
    if bad.any():
        names = [genes(morph)[i].name for i in np.flatnonzero(bad)]
        raise ValueError(f"genome has non-finite values (NaN/inf) in: {', '.join(names)}")
    return np.clip(g, 0.0, 1.0)


def decode(genome: object, morph: Morphology) -> GaitParams:
    """Map a genome to Table 1's ranges (0 -> low bound, 1 -> high bound)."""
    g = check_genome(genome, morph)
    values = {gene.name: gene.decode(float(x)) for gene, x in zip(genes(morph), g)}
    return GaitParams(**values)


def parse_genome(text: str, morph: Morphology) -> np.ndarray:
    """Parse ``"0.5,0.3,..."`` from the command line into a checked genome; a ``GenomeError`` says what is wrong."""
    hint = "copy a genome from a session's best.json, or leave --genome out for the default gait"
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise GenomeError(f"genome {text!r} is not a comma-separated list of numbers", hint) from None
    try:
        g = check_genome(values, morph)
    except ValueError as exc:  # wrong length or NaN/inf: the user's typing, not a bug
        raise GenomeError(str(exc), hint) from None
    outside = [f"{gene.name} = {v:g}" for gene, v in zip(genes(morph), values) if not 0.0 <= v <= 1.0]
    if outside:  # the optimizers clamp; a typed genome outside the cube is a mistake, not a gait
        raise GenomeError(f"genes must be in [0, 1] (0 = Table 1's low bound, 1 = its high bound): {', '.join(outside)}", hint)
    return g


def default_genome(morph: Morphology) -> np.ndarray:
    """A sensible hand-made gait: a long, low stride with a moderate ankle kick."""
    spline = [0.8, 0.6, 0.2, 0.2, 0.4, 0.2]
    ankle = [0.3, 0.6, 0.2] if morph.ankle_driven else []
    return np.array(spline + ankle, dtype=float)


def zero_stride_genome(morph: Morphology) -> np.ndarray:
    """A gait that steps in place: touchdown = liftoff = 0, controls straight above."""
    spline = [0.0, 0.0, 0.5, 1.0, 1.0, 0.5]
    ankle = [0.0, 0.0, 0.0] if morph.ankle_driven else []
    return np.array(spline + ankle, dtype=float)
