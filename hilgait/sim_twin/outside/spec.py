"""The outside rig's constants as data: a reality file with ``engine = "mujoco"`` (``examples/reality/outside*.toml``).

Every constant is its own model's, not one of the twin's (``TwinPhysics``)
with another value: the servo is a current-limited P controller behind a
gearbox with backlash (a separate rotor), the floor is MuJoCo's soft contact,
the hub drags its cable. Units are in the key names. Unknown keys, wrong types
and out-of-range values are refused with the file and the key named, as for
twin files. The defaults here are nominal; a committed rig file spells out
every key, so changing a default never changes a frozen rig.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from hilgait.sim_twin.physics import PhysicsError

VERSION = 1
ENGINE = "mujoco"


@dataclass(frozen=True)
class World:
    timestep_s: float = 0.001  # MuJoCo's step (the twin's PyBullet runs at 1/240 s)
    solver_iterations: int = 50


@dataclass(frozen=True)
class Servo:
    """One AX-18A: a P controller on the output pot, PWM into a DC motor whose current is limited, through a gearbox with play."""

    stall_torque_nm: float = 1.8  # at the horn, full duty, the supply voltage
    no_load_speed_rad_s: float = 10.2  # at the horn, full duty
    current_limit_nm: float = 1.5  # the firmware's current cap as horn torque, at torque limit 1023 (the register scales it)
    full_duty_error_deg: float = 6.0  # position error at which the P controller's duty saturates
    deadband_deg: float = 0.3  # no duty inside it
    control_hz: float = 500.0  # the controller's update rate (duty held between updates)
    latency_s: float = 0.004  # a goal acts this long after it is written (USB + bus + firmware)
    backlash_deg: float = 0.5  # total play between rotor and horn (a tendon limit in MuJoCo: hysteresis for free)
    gear_timeconst_s: float = 0.004  # MuJoCo solref time constant of the gear's contact when the play is taken up (its stiffness)
    rotor_inertia_kg_m2: float = 1.2e-3  # the rotor through the gearbox, at the horn (MuJoCo armature on the rotor joint)
    horn_inertia_kg_m2: float = 5.0e-5  # the output stage, on the output joint
    coulomb_nm: float = 0.04  # gear dry friction at the horn (MuJoCo frictionloss on the rotor)
    viscous_nm_s: float = 0.02  # gear viscous friction (MuJoCo damping on the rotor), on top of the motor's back-EMF


@dataclass(frozen=True)
class Masses:
    """Factors on the morphology's masses, and where each leg link's centre of mass sits (the twin puts it mid-link)."""

    body_scale: float = 1.0
    beam_scale: float = 1.0
    thigh_scale: float = 1.0
    shank_scale: float = 1.0
    foot_scale: float = 1.0
    thigh_com_fraction: float = 0.5  # of the thigh's length below the hip (the knee servo pulls it down)
    shank_com_fraction: float = 0.5  # of the shank's length below the knee (an ankle servo pulls it down)


@dataclass(frozen=True)
class Contact:
    """MuJoCo's soft contact between the floor and the robot (the floor's friction wins: geom priority)."""

    friction: float = 0.9  # sliding
    torsional_friction: float = 0.005  # m (condim 4)
    solref_timeconst_s: float = 0.02
    solref_dampratio: float = 1.0
    solimp_dmin: float = 0.9
    solimp_dmax: float = 0.95
    solimp_width_m: float = 0.001


@dataclass(frozen=True)
class Hub:
    yaw_coulomb_nm: float = 0.02  # MuJoCo frictionloss on the yaw hinge
    yaw_viscous_nm_s: float = 0.0
    pitch_coulomb_nm: float = 0.0
    cable_drag_nm_per_lap: float = 0.0  # extra dry drag on the yaw axis per lap walked since the world was built (a cable winding up)


@dataclass(frozen=True)
class Noise:
    position_ticks: float = 0.0  # 1-sigma pot noise on every position read, before the tick rounding


@dataclass(frozen=True)
class Variation:
    """Per-trial spreads (relative, 1-sigma), drawn from ``(seed, trial)``."""

    ground_friction: float = 0.0  # floor friction x exp(s z)
    hub_friction: float = 0.0  # every hub friction and the cable drag x exp(s z)
    battery: float = 0.0  # supply voltage x (1 + s z), all servos: stall torque and no-load speed with it
    servo_heat: float = 0.0  # per servo, stall torque x (1 - min(s |z|, 0.9)): a hot winding's resistance
    seed: int = 0


@dataclass(frozen=True)
class OutsidePhysics:
    """Everything the outside rig is made of besides the morphology's geometry."""

    engine: str = ENGINE
    world: World = field(default_factory=World)
    servo: Servo = field(default_factory=Servo)
    masses: Masses = field(default_factory=Masses)
    contact: Contact = field(default_factory=Contact)
    hub: Hub = field(default_factory=Hub)
    noise: Noise = field(default_factory=Noise)
    variation: Variation = field(default_factory=Variation)

    def __post_init__(self) -> None:
        check_outside(self)

    def to_dict(self) -> dict[str, Any]:
        return {"version": VERSION, **asdict(self)}


# (section.key) -> (low, high): physically sensible; values outside are refused
RANGES: dict[str, tuple[float, float]] = {
    "world.timestep_s": (1e-4, 0.005), "world.solver_iterations": (1, 1000),
    "servo.stall_torque_nm": (0.1, 10.0), "servo.no_load_speed_rad_s": (0.5, 50.0), "servo.current_limit_nm": (0.05, 10.0),
    "servo.full_duty_error_deg": (0.1, 90.0), "servo.deadband_deg": (0.0, 10.0), "servo.control_hz": (20.0, 10000.0),
    "servo.latency_s": (0.0, 0.1), "servo.backlash_deg": (0.0, 10.0), "servo.gear_timeconst_s": (2e-4, 0.1),
    "servo.rotor_inertia_kg_m2": (1e-6, 0.1), "servo.horn_inertia_kg_m2": (0.0, 0.01), "servo.coulomb_nm": (0.0, 2.0),
    "servo.viscous_nm_s": (0.0, 5.0),
    "masses.body_scale": (0.1, 10.0), "masses.beam_scale": (0.1, 10.0), "masses.thigh_scale": (0.1, 10.0),
    "masses.shank_scale": (0.1, 10.0), "masses.foot_scale": (0.1, 10.0),
    "masses.thigh_com_fraction": (0.05, 0.95), "masses.shank_com_fraction": (0.05, 0.95),
    "contact.friction": (0.01, 5.0), "contact.torsional_friction": (0.0, 0.1), "contact.solref_timeconst_s": (2e-4, 0.5),
    "contact.solref_dampratio": (0.05, 10.0), "contact.solimp_dmin": (0.01, 0.9999), "contact.solimp_dmax": (0.01, 0.9999),
    "contact.solimp_width_m": (1e-5, 0.1),
    "hub.yaw_coulomb_nm": (0.0, 5.0), "hub.yaw_viscous_nm_s": (0.0, 5.0), "hub.pitch_coulomb_nm": (0.0, 5.0),
    "hub.cable_drag_nm_per_lap": (0.0, 1.0),
    "noise.position_ticks": (0.0, 20.0),
    "variation.ground_friction": (0.0, 1.0), "variation.hub_friction": (0.0, 2.0), "variation.battery": (0.0, 0.3),
    "variation.servo_heat": (0.0, 0.5), "variation.seed": (0, 2**63 - 1),
}
INTEGERS = ("world.solver_iterations", "variation.seed")


def check_outside(p: OutsidePhysics, source: str = "outside rig") -> None:
    if p.engine != ENGINE:
        raise PhysicsError(f"{source}: engine: {p.engine!r} is not {ENGINE!r}")
    for key, (lo, hi) in RANGES.items():
        section, _, name = key.partition(".")
        v = getattr(getattr(p, section), name)
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            raise PhysicsError(f"{source}: [{section}].{name}: {v!r} is outside [{lo:g}, {hi:g}]")
    if p.contact.solimp_dmin > p.contact.solimp_dmax:
        raise PhysicsError(f"{source}: [contact].solimp_dmin {p.contact.solimp_dmin:g} is above solimp_dmax {p.contact.solimp_dmax:g}")


def is_outside_document(data: dict[str, Any]) -> bool:
    """True for a parsed reality file that names an engine (the outside rig's), not a twin physics."""
    return "engine" in data


def parse_outside(data: dict[str, Any], source: str) -> OutsidePhysics:
    """Validate a parsed TOML document into ``OutsidePhysics``: unknown keys refused, types and ranges checked."""
    data = dict(data)
    version = data.pop("version", VERSION)
    if version != VERSION:
        raise PhysicsError(f"{source}: version must be {VERSION}, got {version!r}")
    engine = data.pop("engine", None)
    if engine != ENGINE:
        raise PhysicsError(f"{source}: engine must be {ENGINE!r} (the only outside engine), got {engine!r}")
    sections = {f.name for f in fields(OutsidePhysics)} - {"engine"}
    unknown = sorted(set(data) - sections)
    if unknown:
        raise PhysicsError(f"{source}: unknown key {unknown[0]!r}; known: engine, {', '.join(sorted(sections))}, version")
    values: dict[str, Any] = {}
    for name, table in data.items():
        cls = type(getattr(OutsidePhysics(), name))
        if not isinstance(table, dict):
            raise PhysicsError(f"{source}: [{name}] must be a table")
        known = {f.name for f in fields(cls)}
        bad = sorted(set(table) - known)
        if bad:
            raise PhysicsError(f"{source}: [{name}]: unknown key {bad[0]!r}; known keys: {', '.join(sorted(known))}")
        for key, v in table.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise PhysicsError(f"{source}: [{name}].{key}: must be a number, got {v!r}")
            if f"{name}.{key}" in INTEGERS and v != int(v):
                raise PhysicsError(f"{source}: [{name}].{key}: must be a whole number, got {v!r}")
        values[name] = cls(**{k: (int(v) if f"{name}.{k}" in INTEGERS else float(v)) for k, v in table.items()})
    try:
        return OutsidePhysics(**values)
    except PhysicsError as exc:
        raise PhysicsError(str(exc).replace("outside rig", source, 1)) from None


def load_outside(path: str | Path) -> OutsidePhysics:
    """Read and validate an outside rig file; a missing or broken file is a ``PhysicsError`` naming it."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PhysicsError(f"reality file {path}: cannot read it ({exc.strerror})", "give a file such as examples/reality/outside.toml") from None
    except tomllib.TOMLDecodeError as exc:
        raise PhysicsError(f"reality file {path}: not valid TOML: {exc}") from None
    return parse_outside(data, str(path))


def outside_setting(p: OutsidePhysics) -> dict[str, Any]:
    """The rig as a journal stores it (JSON-exact)."""
    return json.loads(json.dumps(p.to_dict(), sort_keys=True))


def is_varying_outside(p: OutsidePhysics) -> bool:
    v = p.variation
    return bool(v.ground_friction or v.hub_friction or v.battery or v.servo_heat or p.noise.position_ticks)


def describe_outside(p: OutsidePhysics) -> str:
    """One line: the engine and the constants that say most about the rig."""
    s, v = p.servo, p.variation
    varying = "per-trial variation on" if is_varying_outside(p) else "no per-trial variation"
    return (
        f"the outside rig (MuJoCo): P-controlled servos, full duty at {s.full_duty_error_deg:g} deg, stall {s.stall_torque_nm:g} N m, "
        f"current cap {s.current_limit_nm:g} N m, backlash {s.backlash_deg:g} deg, latency {s.latency_s * 1000:g} ms; "
        f"floor friction {p.contact.friction:g}, cable drag {p.hub.cable_drag_nm_per_lap:g} N m/lap; {varying} (seed {v.seed})"
    )
