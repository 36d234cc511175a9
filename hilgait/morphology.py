"""The robot's body as data: morphologies, link lengths, masses and joint limits.

Numbers are SI (m, kg, rad). Frame convention for every leg (the gait plane):
x points forward along the walking direction, y points *down* from the hip
centre, as in the paper's Fig. 4 where foot targets are given relative to the
hip. Joint angles:

* hip ``q1``: angle of the thigh from straight down, positive swings forward;
* knee ``q2``: flexion, positive folds the shank backward (a human knee);
* ankle ``q3``: 0 is the paper's 90-degree ankle (foot at right angles to the
  shank), positive lifts the toe; the foot's angle to the ground is
  ``q1 - q2 + q3`` (0 = flat).

Link lengths are chosen so that Table 1's ranges are reachable: the ground
line lies ``stance_height`` = 0.33 m below the hip, so touchdown/liftoff
points (|x| <= 0.235 m) are at most 0.405 m from the hip and the control
points (x in [-0.325, 0.235] m, y in [0.285, 0.325] m) at most 0.432 m; the
effective leg (thigh + shank, + foot height for the foot morphologies) is
0.44 m long. The active morphology's ankle sits 0.04 m above the sole, so its
farthest control point (0.407 m from the hip to the ankle) is 7 mm beyond its
0.40 m thigh+shank and is clamped to the workspace edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from hilgait.errors import UserError

MORPHOLOGIES: tuple[str, ...] = ("nofoot", "static", "active")

#: AX-18A: 1024 ticks over 300 degrees, 512 = centre.
AX18_RANGE_RAD = math.radians(300.0)
AX18_TICK_RAD = AX18_RANGE_RAD / 1024.0
AX18_STALL_TORQUE_NM = 1.8
AX18_MAX_SPEED_RAD_S = 97.0 * 2.0 * math.pi / 60.0  # 97 rpm no-load at 12 V
AX18_MASS_KG = 0.0559


@dataclass(frozen=True)
class JointLimit:
    """Mechanical limits of one joint in radians (within the AX-18's +/-150 deg)."""

    lower: float
    upper: float

    def __post_init__(self) -> None:
        if not -AX18_RANGE_RAD / 2 <= self.lower < self.upper <= AX18_RANGE_RAD / 2:
            raise ValueError(
                f"joint limit [{self.lower}, {self.upper}] rad must satisfy "
                f"-{AX18_RANGE_RAD / 2:.3f} <= lower < upper <= {AX18_RANGE_RAD / 2:.3f} (AX-18 range)"
            )


HIP_LIMIT = JointLimit(math.radians(-100.0), math.radians(100.0))
KNEE_LIMIT = JointLimit(math.radians(-5.0), math.radians(145.0))
ANKLE_LIMIT = JointLimit(math.radians(-100.0), math.radians(130.0))  # flat foot needs q3 = q2 - q1, up to ~100 deg


@dataclass(frozen=True)
class Morphology:
    """One of the paper's three leg designs, with the numbers the IK and twin need."""

    name: str
    thigh: float = 0.22  # m, hip axis to knee axis
    shank: float = 0.22  # m, knee axis to the contact point (nofoot) or ankle axis
    foot_height: float = 0.0  # m, ankle axis above the sole (0 for nofoot)
    foot_toe: float = 0.0  # m, sole length ahead of the ankle
    foot_heel: float = 0.0  # m, sole length behind the ankle
    stance_height: float = 0.33  # m, ground line below the hip axis
    hub_radius: float = 0.55  # m, hub axis to the body centre (the path radius)
    leg_spacing: float = 0.10  # m, lateral distance between the two legs
    body_mass: float = 0.40  # kg: frame, 2 hip servos, wiring
    beam_mass: float = 0.30  # kg: boom from hub to body
    thigh_mass: float = 0.11  # kg: PLA thigh + knee servo
    shank_mass: float = 0.04  # kg: PLA shank (+ ankle servo for the foot designs)
    foot_mass: float = 0.0  # kg
    ankle_driven: bool = False  # the ankle follows the gait with the Eq. 1 kick (active); else locked flat (static)
    joint_names: tuple[str, ...] = field(default=())

    @property
    def has_ankle(self) -> bool:
        return self.foot_height > 0.0

    @property
    def joints_per_leg(self) -> int:
        return 3 if self.has_ankle else 2

    @property
    def limits(self) -> tuple[JointLimit, ...]:
        leg = (HIP_LIMIT, KNEE_LIMIT, ANKLE_LIMIT)[: self.joints_per_leg]
        return leg + leg

    @property
    def lower(self) -> tuple[float, ...]:
        return tuple(lim.lower for lim in self.limits)

    @property
    def upper(self) -> tuple[float, ...]:
        return tuple(lim.upper for lim in self.limits)


def _names(n_per_leg: int) -> tuple[str, ...]:
    parts = ("hip", "knee", "ankle")[:n_per_leg]
    return tuple(f"{side}_{p}" for side in ("left", "right") for p in parts)


_FOOT: dict[str, Any] = dict(foot_height=0.04, foot_toe=0.07, foot_heel=0.03, foot_mass=0.03, shank=0.18, shank_mass=0.04 + AX18_MASS_KG)

NOFOOT = Morphology("nofoot", joint_names=_names(2))
STATIC = Morphology("static", joint_names=_names(3), **_FOOT)
ACTIVE = Morphology("active", joint_names=_names(3), ankle_driven=True, **_FOOT)

_BY_NAME = {m.name: m for m in (NOFOOT, STATIC, ACTIVE)}


def morphology(name: str) -> Morphology:
    """Look a morphology up by name; a clear error names the valid choices."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise UserError(f"unknown morphology {name!r}: choose one of {', '.join(MORPHOLOGIES)}") from None
