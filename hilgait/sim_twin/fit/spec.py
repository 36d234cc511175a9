"""What a twin fit searches: the physical constants, their box, the [0, 1] encoding, and the flags that bound the fit.

Parameters are searched in [0, 1] per parameter (``FIT_RANGES``: linear, or
logarithmic where the constant spans decades), from the base physics' values.
The default subset is the servo law's constants (the ax18 law's five, or the
stiff law's gain) plus the body's (``BODY_PARAMS``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hilgait.errors import UserError
from hilgait.sim_twin.physics import RANGES, SERVO_LAWS, TwinPhysics

AX18_PARAMS = ("ax18.compliance_slope_ticks", "ax18.compliance_margin_ticks", "ax18.punch_fraction", "ax18.backlash_deg", "ax18.latency_s")
STIFF_PARAMS = ("stiff.position_gain",)
BODY_PARAMS = ("masses.body_scale", "contact.ground_friction", "hub.yaw_coulomb_nm")
DEFAULT_PARAMS = (*AX18_PARAMS, *BODY_PARAMS)

# (low, high, log scale): where the fit looks (inside physics.RANGES); keys not listed use RANGES, linear
FIT_RANGES: dict[str, tuple[float, float, bool]] = {
    "ax18.compliance_slope_ticks": (4.0, 128.0, True),
    "ax18.compliance_margin_ticks": (0.0, 8.0, False),
    "ax18.punch_fraction": (0.0, 0.3, False),
    "ax18.backlash_deg": (0.0, 3.0, False),
    "ax18.latency_s": (0.0, 0.04, False),
    "ax18.gear_coulomb_nm": (0.0, 0.3, False),  # the gear's dry friction: an AX-18's is a few hundredths of a N m at the horn
    "stiff.position_gain": (0.02, 2.0, True),
    "stiff.velocity_gain": (0.1, 3.0, True),
    "masses.body_scale": (0.5, 2.0, True), "masses.beam_scale": (0.5, 2.0, True), "masses.thigh_scale": (0.5, 2.0, True),
    "masses.shank_scale": (0.5, 2.0, True), "masses.foot_scale": (0.5, 2.0, True),
    "contact.ground_friction": (0.2, 1.5, True),
    "hub.yaw_coulomb_nm": (0.0, 0.3, False), "hub.yaw_viscous_nm_s": (0.0, 0.3, False), "hub.pitch_coulomb_nm": (0.0, 0.3, False),
    "servo_model.armature_kg_m2": (1e-4, 1e-2, True), "servo_model.damping_nm_s": (0.02, 1.0, True),
}


DEFAULT_ENSEMBLE = 5  # members of a fit's ensemble: K <= 5 walks each genome 5 times in a session, where the budget is


class FitError(UserError):
    """A fit that cannot be made from these logs (nothing is written)."""


def fit_range(key: str) -> tuple[float, float, bool]:
    if key in FIT_RANGES:
        return FIT_RANGES[key]
    lo, hi = RANGES[key]
    return lo, hi, False


def check_params(params: Sequence[str], servo: str) -> tuple[str, ...]:
    """The parameters to fit for the ``servo`` law (its own law's parameters only), refused when unknown."""
    out = []
    for p in params:
        if p not in RANGES:
            raise FitError(f"--params: {p!r} is not a twin parameter; known: {', '.join(sorted(RANGES))}")
        law = p.partition(".")[0]
        if law in SERVO_LAWS and law != servo:
            continue  # the other law's constants do not act on this one
        if p not in out:
            out.append(p)
    if not out:
        raise FitError(f"--params: none of {', '.join(params)} acts on the {servo} servo law")
    return tuple(out)


def params_for(servo: str, params: Sequence[str] | None) -> tuple[str, ...]:
    """The default subset for a law (the ax18 law's five constants, or the stiff law's gain, plus the body's), or the given ones."""
    if params is None:
        params = (*(AX18_PARAMS if servo == "ax18" else STIFF_PARAMS), *BODY_PARAMS)
    return check_params(params, servo)


def to_unit(key: str, value: float) -> float:
    lo, hi, log = fit_range(key)
    v = min(max(value, lo), hi)
    if log:
        return (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (v - lo) / (hi - lo)


def from_unit(key: str, x: float) -> float:
    lo, hi, log = fit_range(key)
    x = min(max(float(x), 0.0), 1.0)
    return math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))) if log else lo + x * (hi - lo)


def physics_value(physics: TwinPhysics, key: str) -> float:
    section, _, name = key.partition(".")
    return float(getattr(getattr(physics, section), name))


def candidate(base: TwinPhysics, params: Sequence[str], x: np.ndarray) -> TwinPhysics:
    return base.with_values(**{k: from_unit(k, v) for k, v in zip(params, x)})


@dataclass(frozen=True)
class FitSpec:
    """What to fit and how much to spend (``hilgait twin fit`` flags)."""

    servo: str = "ax18"  # "stiff" | "ax18" | "both" (each fitted, the better one on held-out trials kept)
    params: tuple[str, ...] | None = None  # None: the law's default subset (``params_for``)
    evaluations: int = 120  # candidate twins per law (CMA-ES evaluations): 50 trials fit in ~3-4 min on 2 cores (docs/benchmarks.md)
    periods: int = 4  # scored periods replayed per training trial (validation replays all)
    holdout: float = 0.3  # fraction of genomes held out for validation
    seed: int = 1
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)  # all cores, as evolve and study (results do not depend on it)
    sigma0: float = 0.3  # CMA-ES initial step, in the [0, 1] parameter box
    popsize: int | None = None  # None: pycma's 4 + 3 ln(n)
    weights: tuple[float, float] = (1.0, 1.0)  # (w_q, w_d) of the loss
    ensemble: int | None = None  # members of the ensemble written beside the fit (a bootstrap over the gaits); 0: one twin; None: 5, at most --evaluations
    calibrate: bool = False  # widen the ensemble's members until the held-out speeds fall inside their range at the nominal rate (fit/spread.py)

    def __post_init__(self) -> None:
        if self.servo not in (*SERVO_LAWS, "both"):
            raise FitError(f"--servo: {self.servo!r} is not one of stiff, ax18, both")
        if self.evaluations < 2:
            raise FitError(f"--evaluations must be >= 2, got {self.evaluations}")
        if self.periods < 1:
            raise FitError(f"--periods must be >= 1, got {self.periods}")
        if not 0.0 < self.holdout < 1.0:
            raise FitError(f"--holdout must be a fraction in (0, 1), got {self.holdout}")
        if self.workers < 1:
            raise FitError(f"--workers must be >= 1, got {self.workers}")
        if self.ensemble is not None and (self.ensemble < 0 or self.ensemble == 1):
            raise FitError(
                f"--ensemble {self.ensemble}: an ensemble needs K >= 2 members", "give --ensemble 5 (the default), or --ensemble 0 for one twin",
            )
        if self.calibrate and self.members < 2:
            raise FitError(
                "--calibrate widens an ensemble's spread, and --ensemble is 0 (one twin)", "give --ensemble K >= 2 (default 5), or leave --calibrate out",
            )
        if self.ensemble is not None and self.ensemble > self.evaluations:
            raise FitError(
                f"--ensemble {self.ensemble}: its members are candidates the search walks, and --evaluations is {self.evaluations}",
                f"give --evaluations of at least {self.ensemble}, or a smaller --ensemble",
            )

    @property
    def members(self) -> int:
        """The ensemble's K (0: one twin): ``ensemble``, or ``DEFAULT_ENSEMBLE`` capped at the evaluations."""
        return min(DEFAULT_ENSEMBLE, self.evaluations) if self.ensemble is None else self.ensemble

    def laws(self) -> tuple[str, ...]:
        return SERVO_LAWS if self.servo == "both" else (self.servo,)
