"""Eq. 2 of the paper, the one function that scores a gait.

Per gait period k:

    r_k = dpos_k - 3.5e-4 * djoints_k - 5 * angle_k - 1/2

Units (a choice; the paper's Box2D units are not SI): ``dpos`` is the arc
distance walked in the period in **centimetres**, ``djoints`` the summed
absolute joint travel in the period in **degrees** (over all joints and control
ticks), ``angle`` the mean absolute body pitch in **radians** (Box2D's hull
angle unit). Fitness = sum of r_k over the 12 scored periods, so a robot that
stands still scores -6, and each centimetre walked adds 1.
"""

from __future__ import annotations

import numpy as np

JOINT_COST = 3.5e-4  # per degree of joint travel
ANGLE_COST = 5.0  # per radian of body pitch
PERIOD_COST = 0.5  # per period


def period_rewards(dpos_m: np.ndarray, djoints_rad: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Eq. 2 for each period from SI inputs (m, rad, rad); the unit conversions live here."""
    dpos_cm = 100.0 * np.asarray(dpos_m, dtype=float)
    djoints_deg = np.degrees(np.asarray(djoints_rad, dtype=float))
    return dpos_cm - JOINT_COST * djoints_deg - ANGLE_COST * np.abs(np.asarray(angle_rad, dtype=float)) - PERIOD_COST


def fitness(dpos_m: np.ndarray, djoints_rad: np.ndarray, angle_rad: np.ndarray) -> float:
    """The paper's fitness: Eq. 2 summed over the scored periods."""
    return float(period_rewards(dpos_m, djoints_rad, angle_rad).sum())
