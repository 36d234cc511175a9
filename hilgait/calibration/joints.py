"""Joint zero offsets from a known pose: offset = servo reading - true angle, per joint.

The robot is held in a known pose (default: the morphology's zero pose, legs
straight down, feet at right angles) with torque off; the driver reads every
joint; the offsets are what the driver must subtract from its readings (and
add to its goals) so that the gait's angles are the body's angles.
"""

from __future__ import annotations

import math

import numpy as np

from hilgait.calibration.file import JointsCal
from hilgait.errors import UserError
from hilgait.morphology import Morphology

MAX_OFFSET = math.radians(20.0)


def joint_offsets(morph: Morphology, measured: np.ndarray, pose: np.ndarray | None = None, max_offset: float = MAX_OFFSET) -> JointsCal:
    """Offsets (rad) of every joint of ``morph``: ``measured - pose``; refuses implausible ones (a horn off by a spline)."""
    n = len(morph.joint_names)
    measured = np.asarray(measured, dtype=float)
    pose = np.zeros(n) if pose is None else np.asarray(pose, dtype=float)
    if measured.shape != (n,) or pose.shape != (n,) or not (np.isfinite(measured).all() and np.isfinite(pose).all()):
        raise ValueError(f"need {n} finite angles in rad for {', '.join(morph.joint_names)}")  # the caller checks a user's --pose first
    offsets = measured - pose
    bad = [f"{name} {math.degrees(o):+.1f} deg" for name, o in zip(morph.joint_names, offsets) if abs(o) > max_offset]
    if bad:
        raise UserError(
            f"offsets beyond {math.degrees(max_offset):.0f} deg: {', '.join(bad)}",
            "is the robot in the known pose (--pose), is a horn mounted a spline off?",
        )
    return JointsCal(morph.name, tuple(morph.joint_names), tuple(float(o) for o in offsets))
