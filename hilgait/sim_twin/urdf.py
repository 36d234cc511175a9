"""The hub rig as a URDF built from a ``Morphology``: hub, beam, body and two legs.

Chain: a fixed hub base -> ``hub_yaw`` (continuous, vertical axis) ->
``hub_pitch`` (revolute, horizontal, +/-0.35 rad, so the body can ride up and
down) -> the beam (``hub_radius`` long) -> the body, rigidly fixed at the beam's
end -> per leg ``hip`` -> ``knee`` [-> ``ankle``]. The body therefore stays level
about its roll axis exactly, and pitches only by the beam's pitch angle
(asin(dz / 0.55 m): 1 cm of ride height is 1.04 degrees).

The body frame has x forward (tangent to the circle, walking counter-clockwise
seen from above) and y towards the hub, so the ``left`` leg is the inner one.
Joint axes follow ``hilgait.morphology``'s sign conventions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from hilgait.morphology import Morphology
from hilgait.sim_twin.physics import Masses

HUB_JOINTS = ("hub_yaw", "hub_pitch")
TIP_RADIUS = 0.012  # m, the nofoot shank's rounded tip
SOLE_THICKNESS = 0.008  # m
LINK_WIDTH = 0.03  # m, the legs' PLA profile
# The servo's rotor seen through its 254:1 gearbox: J_rotor x 254^2 ~ 1.6e-8 kg m^2 x 64,516 ~ 1e-3 kg m^2,
# 40x a foot's own inertia. PyBullet has no armature, so each servo-driven link carries it about the
# joint axis (y). It keeps the light distal links from being flung by contact and makes the servo
# damping (physics.ServoModel.damping_nm_s) integrate stably: dt b / J = (1/240) x 0.18 / 1e-3 = 0.74 < 1.
# The default of ``physics.ServoModel.armature_kg_m2``; a twin file may change it.
ARMATURE = 1.0e-3


@dataclass(frozen=True)
class RigLayout:
    """Where things are in the world, derived from the morphology."""

    pivot_height: float  # m, hub pitch axis above the ground = hip height with the beam level
    body_size: tuple[float, float, float]  # m, box (forward, lateral, up)


def layout(morph: Morphology) -> RigLayout:
    return RigLayout(pivot_height=morph.stance_height, body_size=(0.12, morph.leg_spacing + 0.04, 0.06))


def _inertial(mass: float, ixx: float, iyy: float, izz: float, xyz: str = "0 0 0") -> str:
    return (
        f'<inertial><origin xyz="{xyz}"/><mass value="{mass:.6f}"/>'
        f'<inertia ixx="{ixx:.3e}" ixy="0" ixz="0" iyy="{iyy:.3e}" iyz="0" izz="{izz:.3e}"/></inertial>'
    )


def _box_link(name: str, mass: float, size: tuple[float, float, float], xyz: str, collide: bool = True, armature: float = 0.0) -> str:
    sx, sy, sz = size
    geom = f'<geometry><box size="{sx} {sy} {sz}"/></geometry>'
    # The armature is a rotor disc about y: I_y = J, I_x = I_z = J / 2 (keeps the tensor physical).
    ixx, iyy, izz = mass * (sy**2 + sz**2) / 12 + armature / 2, mass * (sx**2 + sz**2) / 12 + armature, mass * (sx**2 + sy**2) / 12 + armature / 2
    inertia = _inertial(mass, ixx, iyy, izz, xyz)
    collision = f'<collision><origin xyz="{xyz}"/>{geom}</collision>' if collide else ""
    return f'<link name="{name}">{inertia}<visual><origin xyz="{xyz}"/>{geom}</visual>{collision}</link>'


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, axis: str = "0 1 0", rpy: str = "0 0 0", limit: tuple[float, float] | None = None) -> str:
    lim = f'<limit lower="{limit[0]:.6f}" upper="{limit[1]:.6f}" effort="100" velocity="100"/>' if limit else ""
    ax = f'<axis xyz="{axis}"/>' if kind != "fixed" else ""
    return f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/>{ax}{lim}</joint>'


def _leg(side: str, y: float, morph: Morphology, armature: float) -> list[str]:
    w = LINK_WIDTH
    parts: list[str] = []
    hip_l, knee_l, ankle_l = morph.limits[0], morph.limits[1], morph.limits[morph.joints_per_leg - 1]
    parts.append(_box_link(f"{side}_thigh", morph.thigh_mass, (w, w, morph.thigh), f"0 0 {-morph.thigh / 2}", collide=False, armature=armature))
    # Hip axis -y: positive q1 swings the foot forward (+x).
    parts.append(_joint(f"{side}_hip", "revolute", "body", f"{side}_thigh", f"0 {y} 0", "0 -1 0", limit=(hip_l.lower, hip_l.upper)))
    if morph.has_ankle:
        parts.append(_box_link(f"{side}_shank", morph.shank_mass, (w, w, morph.shank), f"0 0 {-morph.shank / 2}", collide=False, armature=armature))
    else:
        m = morph.shank_mass
        r = TIP_RADIUS
        # The shank ends in a sphere whose lowest point is exactly ``shank`` below the knee.
        ixx, iyy, izz = m * morph.shank**2 / 12 + armature / 2, m * morph.shank**2 / 12 + armature, m * w**2 / 6 + armature / 2
        inertial = _inertial(m, ixx, iyy, izz, f"0 0 {-morph.shank / 2}")
        parts.append(
            f'<link name="{side}_shank">{inertial}'
            f'<visual><origin xyz="0 0 {-morph.shank / 2}"/><geometry><box size="{w} {w} {morph.shank}"/></geometry></visual>'
            f'<collision><origin xyz="0 0 {-(morph.shank - r)}"/><geometry><sphere radius="{r}"/></geometry></collision></link>'
        )
    # Knee axis +y: positive q2 folds the shank backward.
    parts.append(_joint(f"{side}_knee", "revolute", f"{side}_thigh", f"{side}_shank", f"0 0 {-morph.thigh}", "0 1 0", limit=(knee_l.lower, knee_l.upper)))
    if morph.has_ankle:
        length = morph.foot_toe + morph.foot_heel
        cx = (morph.foot_toe - morph.foot_heel) / 2
        cz = -(morph.foot_height - SOLE_THICKNESS / 2)
        parts.append(_box_link(f"{side}_foot", morph.foot_mass, (length, w * 1.5, SOLE_THICKNESS), f"{cx} 0 {cz}", armature=armature))
        # Ankle axis -y: positive q3 lifts the toe.
        ankle = _joint(f"{side}_ankle", "revolute", f"{side}_shank", f"{side}_foot", f"0 0 {-morph.shank}", "0 -1 0", limit=(ankle_l.lower, ankle_l.upper))
        parts.append(ankle)
    return parts


def rig_urdf(morph: Morphology, masses: Masses = Masses(), armature: float = ARMATURE) -> str:
    """The rig's URDF text for one morphology (SI units): masses from ``morph`` times ``masses``' scales,
    ``armature`` (kg m^2) on every servo-driven link."""
    morph = replace(
        morph, body_mass=morph.body_mass * masses.body_scale, beam_mass=morph.beam_mass * masses.beam_scale, thigh_mass=morph.thigh_mass * masses.thigh_scale,
        shank_mass=morph.shank_mass * masses.shank_scale, foot_mass=morph.foot_mass * masses.foot_scale,
    )
    lay = layout(morph)
    r = morph.hub_radius
    bx, by, bz = lay.body_size
    tiny = _inertial(0.01, 1e-5, 1e-5, 1e-5)
    links = [
        f'<link name="hub"><visual><geometry><cylinder radius="0.03" length="{lay.pivot_height}"/></geometry>'
        f'<origin xyz="0 0 {lay.pivot_height / 2}"/></visual>{tiny}</link>',
        f'<link name="yaw">{tiny}</link>',
        _box_link("beam", morph.beam_mass, (r, 0.015, 0.015), f"{r / 2} 0 0", collide=False),
        _box_link("body", morph.body_mass, lay.body_size, f"0 0 {bz / 2 + 0.01}"),
        _joint("hub_yaw", "continuous", "hub", "yaw", f"0 0 {lay.pivot_height}", "0 0 1"),
        _joint("hub_pitch", "revolute", "yaw", "beam", "0 0 0", "0 1 0", limit=(-0.35, 0.35)),
        # Body x = beam y (tangent, forward when yaw increases); body y = -beam x (towards the hub).
        _joint("body_mount", "fixed", "beam", "body", f"{r} 0 0", rpy=f"0 0 {math.pi / 2}"),
    ]
    links += _leg("left", morph.leg_spacing / 2, morph, armature)
    links += _leg("right", -morph.leg_spacing / 2, morph, armature)
    return f'<?xml version="1.0"?><robot name="hilgait_{morph.name}">{"".join(links)}</robot>'
