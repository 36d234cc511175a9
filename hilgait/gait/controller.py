"""Genome -> joint targets over time: the whole gait controller as one pure function.

Timing (a choice; the paper gives none): a gait period of 1.0 s, of which the
ground state takes 60% (duty 0.6), so each leg's lift state (0.4 s) falls inside
the other leg's ground state and one foot is always down. The two legs run
180 degrees out of phase: the left leg touches down at t = 0, the right at T/2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.ankle import lift_kick
from hilgait.gait.genome import GaitParams, decode
from hilgait.gait.ik import leg_ik
from hilgait.gait.path import foot_path
from hilgait.morphology import Morphology


@dataclass(frozen=True)
class GaitTiming:
    period: float = 1.0  # s, one full gait cycle
    duty: float = 0.6  # fraction of the period in the ground state

    def __post_init__(self) -> None:
        if not self.period > 0.0:
            raise UserError(f"gait period must be > 0 s, got {self.period}")  # a setting ([session].gait_period)
        if not 0.5 <= self.duty < 1.0:
            raise UserError(f"duty must be in [0.5, 1) so one foot is always down, got {self.duty}")  # [session].duty


@dataclass(frozen=True)
class Trajectory:
    """Joint targets at the requested times, in the morphology's joint order."""

    t: np.ndarray  # (n,) s
    q: np.ndarray  # (n, joints) rad, inside the joint limits
    clamped: int  # samples (time x leg) whose target was outside the workspace or the joint limits


def static_ankle(morph: Morphology) -> float:
    """The static morphology's locked ankle angle (rad): the foot flat in the neutral pose.

    We read the paper's "fixed at 90 degrees" as the foot at right angles to the
    leg's axis (the hip-to-sole line), which is vertical in the neutral pose
    (sole on the ground line right under the hip). With a crouched knee the
    shank itself is tilted there, so the ankle is locked at q3 = q2 - q1 of that
    pose (about 49 degrees for the default geometry), not at the servo's centre.
    """
    q1, q2, _ = leg_ik(np.array([[0.0, morph.stance_height - morph.foot_height]]), morph.thigh, morph.shank)
    return float(q2[0] - q1[0])


def leg_angles(params: GaitParams, morph: Morphology, phase: np.ndarray, timing: GaitTiming) -> tuple[np.ndarray, np.ndarray]:
    """One leg's joint angles (n, joints_per_leg) at gait phases, and which samples were clamped."""
    xy, lift = foot_path(params, phase, morph.stance_height, timing.duty)
    if not morph.has_ankle:
        q1, q2, clamped = leg_ik(xy, morph.thigh, morph.shank)
        q = np.stack([q1, q2], axis=1)
    elif not morph.ankle_driven:
        # The ankle is locked at q3 = static_ankle(morph), so knee -> sole is one rigid link:
        #   l2e e(q1 - q2 + delta) = shank e(q1 - q2) + h e(q1 - q2 + q3),
        #   l2e = sqrt(shank^2 + h^2 + 2 shank h cos q3),  delta = atan2(h sin q3, shank + h cos q3).
        q3 = static_ankle(morph)
        h, ls = morph.foot_height, morph.shank
        l2e = np.hypot(ls + h * np.cos(q3), h * np.sin(q3))
        delta = np.arctan2(h * np.sin(q3), ls + h * np.cos(q3))
        q1, q2e, clamped = leg_ik(xy, morph.thigh, l2e)
        q = np.stack([q1, q2e + delta, np.full_like(q1, q3)], axis=1)
    else:
        # Active: the ankle sits foot_height above the sole; keep the foot flat (q3 = q2 - q1),
        # minus the Eq. 1 kick in the lift state (plantarflexion lowers the toe).
        ankle_xy = xy - np.array([0.0, morph.foot_height])
        q1, q2, clamped = leg_ik(ankle_xy, morph.thigh, morph.shank)
        lift_duration = (1.0 - timing.duty) * timing.period
        k = lift_kick(lift, lift_duration, params.ankle_extension_amount, params.ankle_extension_speed, params.ankle_extension_offset)
        q = np.stack([q1, q2, q2 - q1 - k], axis=1)
    lower = np.asarray(morph.lower[: morph.joints_per_leg])
    upper = np.asarray(morph.upper[: morph.joints_per_leg])
    limited = ((q < lower) | (q > upper)).any(axis=1)
    return np.clip(q, lower, upper), clamped | limited


def joint_trajectory(genome: object, morph: Morphology, t: np.ndarray, timing: GaitTiming = GaitTiming()) -> Trajectory:
    """Joint targets for both legs at times ``t`` (s); the genome is validated and clamped."""
    params = decode(genome, morph)
    t = np.asarray(t, dtype=float).reshape(-1)
    phase = t / timing.period
    left, cl = leg_angles(params, morph, phase, timing)
    right, cr = leg_angles(params, morph, phase + 0.5, timing)
    return Trajectory(t=t, q=np.concatenate([left, right], axis=1), clamped=int(cl.sum() + cr.sum()))
