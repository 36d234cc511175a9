"""Analytic planar two-link inverse and forward kinematics of one leg.

Frame: x forward, y down from the hip axis. Hip angle q1 from straight down
(positive forward), knee flexion q2 (positive folds the shank backward):

    foot = l1 (sin q1, cos q1) + l2 (sin(q1 - q2), cos(q1 - q2))

Inverse (knee-back branch, q2 >= 0), with d^2 = x^2 + y^2:

    q2 = acos((d^2 - l1^2 - l2^2) / (2 l1 l2))
    q1 = atan2(x, y) + atan2(l2 sin q2, l1 + l2 cos q2)
"""

from __future__ import annotations

import numpy as np


def leg_fk(q1: np.ndarray, q2: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Foot position (n, 2) from hip and knee angles (n,)."""
    q1 = np.asarray(q1, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    x = l1 * np.sin(q1) + l2 * np.sin(q1 - q2)
    y = l1 * np.cos(q1) + l2 * np.cos(q1 - q2)
    return np.stack([x, y], axis=-1)


def clamp_to_workspace(xy: np.ndarray, l1: float, l2: float, margin: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Pull targets into the annulus |l1 - l2| <= d <= l1 + l2 along their ray from the hip.

    Returns the clamped targets and a boolean mask of those that moved.
    """
    xy = np.asarray(xy, dtype=float)
    d = np.hypot(xy[:, 0], xy[:, 1])
    d_max = (l1 + l2) * (1.0 - margin)
    d_min = abs(l1 - l2) + margin * (l1 + l2)
    target = np.clip(d, d_min, d_max)
    moved = target != d
    # A target at the hip itself has no direction: send it straight down.
    safe = np.where(d > 0.0, d, 1.0)
    direction = np.where((d > 0.0)[:, None], xy / safe[:, None], np.array([0.0, 1.0]))
    return direction * target[:, None], moved


def leg_ik(xy: np.ndarray, l1: float, l2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hip and knee angles (n,) reaching foot targets (n, 2); unreachable targets are clamped.

    Returns (q1, q2, clamped) where ``clamped`` marks targets outside the workspace.
    """
    xy, clamped = clamp_to_workspace(xy, l1, l2)
    x, y = xy[:, 0], xy[:, 1]
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    q2 = np.arccos(np.clip(c2, -1.0, 1.0))
    q1 = np.arctan2(x, y) + np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return q1, q2, clamped
