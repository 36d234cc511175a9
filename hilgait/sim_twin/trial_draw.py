"""What one trial of a varying ("reality") twin draws: its ground friction, hub friction and servo warmth.

Every ``TwinRobot.reset`` is a new, numbered trial; its draws come from a
stream seeded by ``(variation.seed, trial)``, so the same trial number gives the
same draws in any process (``sim_twin.twin``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hilgait.sim_twin.physics import TwinPhysics

VARIATION_STREAM = 0x7A1A  # a trial's draws: default_rng([variation.seed, VARIATION_STREAM, trial])
NOISE_STREAM = 0x7A1B  # its reading noise: default_rng([variation.seed, NOISE_STREAM, trial])
MAX_WARMTH_DROP = 0.9  # a warm servo keeps at least 10 % of its torque limit


@dataclass(frozen=True)
class TrialDraw:
    """What a trial of a varying rig drew (all 1 for a rig without variation): factors on the nominal physics."""

    trial: int
    ground_friction: float  # x contact.ground_friction (the ground's side of each contact)
    hub_friction: float  # x every hub friction (yaw Coulomb and viscous, pitch Coulomb)
    torque: np.ndarray  # per servo, x the commanded torque limit: 1 - warmth drop


def draw_trial(physics: TwinPhysics, trial: int, n_servos: int) -> TrialDraw:
    """Trial ``trial``'s factors: lognormal exp(s z) for the frictions (positive, median 1, ~s relative
    1-sigma), 1 - min(s |z|, 0.9) per servo for warmth; z ~ N(0, 1) from ``(variation.seed, trial)``."""
    v = physics.variation
    if not (v.ground_friction or v.hub_friction or v.servo_warmth):
        return TrialDraw(trial, 1.0, 1.0, np.ones(n_servos))
    z = np.random.default_rng([v.seed, VARIATION_STREAM, trial]).standard_normal(2 + n_servos)
    return TrialDraw(
        trial, float(np.exp(v.ground_friction * z[0])), float(np.exp(v.hub_friction * z[1])),
        1.0 - np.minimum(v.servo_warmth * np.abs(z[2:]), MAX_WARMTH_DROP),
    )
