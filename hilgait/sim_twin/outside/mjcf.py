"""The outside rig's MJCF: the twin's geometry (``hilgait.morphology``, ``sim_twin.rig``'s layout) in MuJoCo's own terms.

Chain as the twin's: world -> ``hub_yaw`` (vertical hinge, unlimited) ->
``hub_pitch`` (+/-0.35 rad) -> the beam -> the body, welded at the beam's end
(body x forward, y towards the hub) -> per leg ``hip`` -> ``knee`` [->
``ankle``], with the twin's axes and signs. What is MuJoCo's and not the twin's:

* every servo is two joints: ``<name>_rotor`` (the motor behind the gearbox:
  armature = the rotor's reflected inertia, the gear's Coulomb and viscous
  friction) on the parent link, and ``<name>`` (the horn) carrying the link;
  a fixed tendon ``horn - rotor`` limited to +/- half the backlash couples them
  through MuJoCo's limit constraint (soft: the gear's compliance), so the
  play has real hysteresis: reversing, the rotor crosses the gap before the
  horn feels it;
* each leg link's centre of mass sits where ``[masses]`` says (a knee servo
  near the knee), not mid-link;
* contact is MuJoCo's soft contact (solref/solimp, torsional friction), the
  floor's friction wins (geom priority); the robot never collides with itself;
* the hub's bearings are MuJoCo frictionloss (dry friction as a constraint).

``lifted``: the bench's world (``twin record --bench``): the floor ``LIFT_M``
lower and both hub axes held at 0 by joint equalities (a locked hub); the
walking rig's text is unchanged.
"""

from __future__ import annotations

import math

from hilgait.morphology import Morphology
from hilgait.sim_twin.outside.spec import OutsidePhysics
from hilgait.sim_twin.urdf import LINK_WIDTH, SOLE_THICKNESS, TIP_RADIUS, layout

PITCH_RANGE = 0.35  # rad, the hub's pitch stop (as the twin's)
LIFT_M = 1.0  # the bench: the floor this far below its walking height
MIN_PLAY_RAD = math.radians(0.01)  # a tendon range must be an interval: backlash 0 is this much


def _inertial(mass: float, com: tuple[float, float, float], diag: tuple[float, float, float]) -> str:
    return f'<inertial pos="{com[0]:.6f} {com[1]:.6f} {com[2]:.6f}" mass="{mass:.6f}" diaginertia="{diag[0]:.4e} {diag[1]:.4e} {diag[2]:.4e}"/>'


def _rod(mass: float, length: float, com_z: float) -> str:
    """A slender link along -z of ``length``, its mass at ``com_z`` (negative, below the joint)."""
    w = LINK_WIDTH
    i_long = mass * (length**2 + w**2) / 12
    return _inertial(mass, (0.0, 0.0, com_z), (i_long, i_long, mass * w**2 / 6))


def _servo_joints(name: str, pos: str, axis: str, limit: tuple[float, float], p: OutsidePhysics) -> tuple[str, str]:
    """(the rotor body placed in the parent, the horn joint for the child): the servo's two halves."""
    s = p.servo
    rotor = (
        f'<body name="{name}_rotor_body" pos="{pos}"><inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>'
        f'<joint name="{name}_rotor" type="hinge" axis="{axis}" armature="{s.rotor_inertia_kg_m2:.6e}" '
        f'frictionloss="{s.coulomb_nm:.6f}" damping="{s.viscous_nm_s:.6f}" limited="false"/></body>'
    )
    horn = f'<joint name="{name}" type="hinge" axis="{axis}" armature="{s.horn_inertia_kg_m2:.6e}" limited="true" range="{limit[0]:.6f} {limit[1]:.6f}"/>'
    return rotor, horn


def _leg(side: str, y: float, morph: Morphology, p: OutsidePhysics) -> str:
    m = p.masses
    w = LINK_WIDTH
    hip_l, knee_l, ankle_l = morph.limits[0], morph.limits[1], morph.limits[morph.joints_per_leg - 1]
    thigh_mass, shank_mass = morph.thigh_mass * m.thigh_scale, morph.shank_mass * m.shank_scale
    hip_rotor, hip = _servo_joints(f"{side}_hip", f"0 {y} 0", "0 -1 0", (hip_l.lower, hip_l.upper), p)
    knee_rotor, knee = _servo_joints(f"{side}_knee", f"0 0 {-morph.thigh}", "0 1 0", (knee_l.lower, knee_l.upper), p)
    shank_com = -morph.shank * m.shank_com_fraction
    if morph.has_ankle:
        length = morph.foot_toe + morph.foot_heel
        cx = (morph.foot_toe - morph.foot_heel) / 2
        cz = -(morph.foot_height - SOLE_THICKNESS / 2)
        fm = morph.foot_mass * m.foot_scale
        ankle_rotor, ankle = _servo_joints(f"{side}_ankle", f"0 0 {-morph.shank}", "0 -1 0", (ankle_l.lower, ankle_l.upper), p)
        size = (length / 2, w * 1.5 / 2, SOLE_THICKNESS / 2)
        sx, sy, sz = (2 * h for h in size)
        foot_inertia = (fm * (sy**2 + sz**2) / 12, fm * (sx**2 + sz**2) / 12, fm * (sx**2 + sy**2) / 12)
        tip = (
            f'{ankle_rotor}<body name="{side}_foot" pos="0 0 {-morph.shank}">{ankle}{_inertial(fm, (cx, 0.0, cz), foot_inertia)}'
            f'<geom name="{side}_sole" class="robot" type="box" size="{size[0]:.6f} {size[1]:.6f} {size[2]:.6f}" pos="{cx:.6f} 0 {cz:.6f}"/></body>'
        )
    else:
        tip = f'<geom name="{side}_tip" class="robot" type="sphere" size="{TIP_RADIUS}" pos="0 0 {-(morph.shank - TIP_RADIUS):.6f}"/>'
    return (
        f'{hip_rotor}<body name="{side}_thigh" pos="0 {y} 0">{hip}{_rod(thigh_mass, morph.thigh, -morph.thigh * m.thigh_com_fraction)}'
        f'{knee_rotor}<body name="{side}_shank" pos="0 0 {-morph.thigh}">{knee}{_rod(shank_mass, morph.shank, shank_com)}{tip}</body></body>'
    )


def rig_mjcf(morph: Morphology, p: OutsidePhysics, lifted: bool = False) -> str:
    """The outside rig's MJCF text for one morphology (SI units, radians); ``lifted``: the bench's world."""
    lay = layout(morph)
    r = morph.hub_radius
    m, c, hub = p.masses, p.contact, p.hub
    body_mass, beam_mass = morph.body_mass * m.body_scale, morph.beam_mass * m.beam_scale
    bx, by, bz = lay.body_size
    body_inertia = (body_mass * (by**2 + bz**2) / 12, body_mass * (bx**2 + bz**2) / 12, body_mass * (bx**2 + by**2) / 12)
    beam_inertia = (beam_mass * 2 * 0.015**2 / 12, beam_mass * (r**2 + 0.015**2) / 12, beam_mass * (r**2 + 0.015**2) / 12)
    solref = f"{c.solref_timeconst_s:.6f} {c.solref_dampratio:.6f}"
    solimp = f"{c.solimp_dmin:.6f} {c.solimp_dmax:.6f} {c.solimp_width_m:.6f}"
    play = max(math.radians(p.servo.backlash_deg) / 2, MIN_PLAY_RAD / 2)
    tendons = "".join(
        f'<fixed name="{n}_gear" limited="true" range="{-play:.8f} {play:.8f}" solreflimit="{p.servo.gear_timeconst_s:.6f} 1" '
        f'solimplimit="0.95 0.99 0.0001"><joint joint="{n}" coef="1"/><joint joint="{n}_rotor" coef="-1"/></fixed>'
        for n in morph.joint_names
    )
    motors = "".join(
        f'<general name="{n}_motor" joint="{n}_rotor" gaintype="fixed" biastype="affine" gainprm="0" biasprm="0 0 0" '
        'forcelimited="true" forcerange="-1 1" ctrllimited="true" ctrlrange="-1 1"/>'
        for n in morph.joint_names
    )
    lock = "".join(f'<joint name="{n}_block" joint1="{n}" active="false"/>' for n in morph.joint_names)
    floor_at = ""
    if lifted:
        lock += '<joint name="hub_yaw_lock" joint1="hub_yaw"/><joint name="hub_pitch_lock" joint1="hub_pitch"/>'
        floor_at = f' pos="0 0 {-LIFT_M}"'
    return (
        f'<mujoco model="hilgait_outside_{morph.name}"><compiler angle="radian" inertiafromgeom="false" autolimits="true"/>'
        f'<option timestep="{p.world.timestep_s:.6f}" gravity="0 0 -9.81" integrator="implicitfast" iterations="{p.world.solver_iterations}" cone="elliptic"/>'
        '<default><geom contype="2" conaffinity="1" condim="4" friction="0.01 0.0001 0.0001" rgba="0.7 0.7 0.7 1"/>'
        '<default class="robot"><geom contype="2" conaffinity="1"/></default></default>'
        f'<worldbody><geom name="floor"{floor_at} type="plane" size="5 5 0.1" contype="1" conaffinity="2" condim="4" priority="1" '
        f'friction="{c.friction:.6f} {c.torsional_friction:.6f} 0.0001" solref="{solref}" solimp="{solimp}"/>'
        f'<body name="yaw" pos="0 0 {lay.pivot_height}"><inertial pos="0 0 0" mass="0.01" diaginertia="1e-5 1e-5 1e-5"/>'
        f'<joint name="hub_yaw" type="hinge" axis="0 0 1" limited="false" frictionloss="{hub.yaw_coulomb_nm:.6f}" damping="{hub.yaw_viscous_nm_s:.6f}"/>'
        f'<body name="beam" pos="0 0 0">{_inertial(beam_mass, (r / 2, 0.0, 0.0), beam_inertia)}'
        f'<joint name="hub_pitch" type="hinge" axis="0 1 0" range="{-PITCH_RANGE} {PITCH_RANGE}" frictionloss="{hub.pitch_coulomb_nm:.6f}"/>'
        f'<body name="body" pos="{r} 0 0" euler="0 0 {math.pi / 2:.9f}">{_inertial(body_mass, (0.0, 0.0, bz / 2 + 0.01), body_inertia)}'
        f'<geom name="body_box" class="robot" type="box" size="{bx / 2} {by / 2} {bz / 2}" pos="0 0 {bz / 2 + 0.01}"/>'
        f'{_leg("left", morph.leg_spacing / 2, morph, p)}{_leg("right", -morph.leg_spacing / 2, morph, p)}'
        '</body></body></body></worldbody>'
        f'<tendon>{tendons}</tendon><actuator>{motors}</actuator><equality>{lock}</equality></mujoco>'
    )
