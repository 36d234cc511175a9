"""The twin's physics as data: every constant in which a real rig can differ from the twin, and its TOML file.

``TwinPhysics()`` is the default twin, fingerprinted bit for bit in tests (the ``stiff`` servo law: a
PyBullet position motor with gain 0.3 at 1.8 N m). A rig is not that: an
AX-18 is a soft P controller (``servo = "ax18"``: torque from the position
error through the compliance margin and slope, punch, the torque limit and
the torque-speed line, with gearbox backlash and a command latency), its
masses, friction and contacts differ, and it walks differently every trial.
``twin fit`` fits these numbers to logged trials; ``--twin FILE`` uses them,
``--reality FILE`` gives the virtual rig its own.

``twin.toml`` (units in the key names; unknown keys and out-of-range values
are refused with the key named)::

    version = 1
    servo = "ax18"                 # "stiff" | "ax18"
    [stiff]   position_gain, velocity_gain
    [ax18]    compliance_margin_ticks, compliance_slope_ticks, punch_fraction, backlash_deg, latency_s, gear_coulomb_nm
    [masses]  body_scale, beam_scale, thigh_scale, shank_scale, foot_scale
    [contact] ground_friction, contact_stiffness, contact_damping  (0 stiffness = PyBullet's default rigid contact)
    [hub]     yaw_coulomb_nm, yaw_viscous_nm_s, pitch_coulomb_nm
    [servo_model]  armature_kg_m2, damping_nm_s
    [noise]   position_ticks                      (reading noise, servo ticks 1-sigma)
    [variation]  ground_friction, hub_friction, servo_warmth, seed  (per-trial spreads of a "reality" rig)
    [fit]     provenance of a fitted file (logs, loss, validation numbers): free-form, kept as written
    ensemble_statistic = "mean-std"   # with [[ensemble]]: "mean", "mean-Kstd" (K a number), or "qPP" (a lower quantile, percent)
    [[ensemble]]  K >= 2 member twins, each a twin file's tables (no [[ensemble]] of its own): a twin you are unsure of
    [randomize]   members, seed, scale: an ensemble drawn around this file's twin (domain randomization, ``RANDOMIZE_SPREADS``)

A file with ``[[ensemble]]`` is still one twin where one twin is walked (its own
top-level constants: the best fit, ``centre()``); the optimizer, the predictions
and the bo prior walk every member (``members()``) and combine them with the
statistic.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from hilgait.atomic import write_atomic
from hilgait.errors import UserError, did_you_mean
from hilgait.morphology import AX18_MAX_SPEED_RAD_S, AX18_STALL_TORQUE_NM

VERSION = 1
SERVO_LAWS = ("stiff", "ax18")
DEFAULT_STATISTIC = "mean-std"  # risk-averse by one member spread: a gait only one member likes does not win (docs/twin.md)
_STATISTIC = re.compile(r"mean(?:-(?P<k>\d+(?:\.\d*)?|\.\d+)?std)?|q(?P<q>\d{1,2})")


class PhysicsError(UserError):
    """A twin or reality file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class StiffServo:
    """Today's servo: PyBullet's position motor (dimensionless gains), force-limited at the torque limit."""

    position_gain: float = 0.3
    velocity_gain: float = 1.0


@dataclass(frozen=True)
class AX18Servo:
    """The AX-18A's own control law (manual, control table 26-29 and 48), torque each physics step.

    tau = 0 inside the margin; outside it, punch + (limit - punch) * (|e| - margin) / slope, capped at
    the limit, signed with e, and along the torque-speed line; e is the goal (as the servo saw it
    ``latency_s`` ago) minus the horn's angle after the gearbox's backlash. The gear's dry friction
    ``gear_coulomb_nm`` opposes the horn's motion, and holds it still against up to that much torque.
    """

    compliance_margin_ticks: float = 1.0  # dead band (register 26/27, default 1)
    compliance_slope_ticks: float = 32.0  # error over which torque ramps to the limit (register 28/29, default 32)
    punch_fraction: float = 32.0 / 1023.0  # minimum torque outside the margin, of the limit (register 48, default 32)
    backlash_deg: float = 0.0  # gearbox dead zone, total
    latency_s: float = 0.0  # a goal takes effect this long after it is written (USB + bus)
    gear_coulomb_nm: float = 0.0  # the gearbox's dry friction at the horn, N m (0: none, the twin as it was); torque on or off


@dataclass(frozen=True)
class Masses:
    """Scale factors on the morphology's masses (``hilgait.morphology``), per part."""

    body_scale: float = 1.0
    beam_scale: float = 1.0
    thigh_scale: float = 1.0
    shank_scale: float = 1.0
    foot_scale: float = 1.0


@dataclass(frozen=True)
class Contact:
    ground_friction: float = 0.9  # lateral friction of the ground and the feet
    contact_stiffness: float = 0.0  # N/m; 0 = PyBullet's default (rigid) contact
    contact_damping: float = 0.0  # N s/m; used with contact_stiffness


@dataclass(frozen=True)
class Hub:
    yaw_coulomb_nm: float = 0.02  # bearing friction at the hub's vertical axis
    yaw_viscous_nm_s: float = 0.0
    pitch_coulomb_nm: float = 0.0


@dataclass(frozen=True)
class ServoModel:
    armature_kg_m2: float = 1.0e-3  # gearbox rotor inertia reflected to each driven link
    damping_nm_s: float = AX18_STALL_TORQUE_NM / AX18_MAX_SPEED_RAD_S  # the DC motor's torque-speed line as joint damping


@dataclass(frozen=True)
class Noise:
    position_ticks: float = 0.0  # 1-sigma reading noise added to each position read


@dataclass(frozen=True)
class Variation:
    """Per-trial spreads of a rig that walks the same gait differently each time (relative, 1-sigma), drawn from a seeded stream."""

    ground_friction: float = 0.0
    hub_friction: float = 0.0
    servo_warmth: float = 0.0  # relative drop of the torque limit (a warm servo is weaker)
    seed: int = 0


@dataclass(frozen=True)
class TwinPhysics:
    """Every physical constant of the twin that a real rig can differ in; the default is today's twin."""

    servo: str = "stiff"
    stiff: StiffServo = field(default_factory=StiffServo)
    ax18: AX18Servo = field(default_factory=AX18Servo)
    masses: Masses = field(default_factory=Masses)
    contact: Contact = field(default_factory=Contact)
    hub: Hub = field(default_factory=Hub)
    servo_model: ServoModel = field(default_factory=ServoModel)
    noise: Noise = field(default_factory=Noise)
    variation: Variation = field(default_factory=Variation)
    fit: dict[str, Any] = field(default_factory=dict)  # provenance of a fitted file; never read by the physics
    ensemble: tuple[TwinPhysics, ...] = ()  # K >= 2 member twins (a twin you are unsure of); () = this one twin
    ensemble_statistic: str = DEFAULT_STATISTIC  # how a genome's K member fitnesses make its one fitness
    randomize: dict[str, Any] = field(default_factory=dict)  # the [randomize] table the ensemble was drawn from (provenance)

    def __post_init__(self) -> None:
        check_physics(self)
        check_ensemble(self)

    def members(self) -> tuple[TwinPhysics, ...]:
        """The twins a genome walks on: the ensemble's members, or this twin alone."""
        return self.ensemble or (self,)

    def centre(self) -> TwinPhysics:
        """The one twin of the file (its top-level constants, without the ensemble): what ``play`` and ``bench twin`` walk."""
        return replace(self, ensemble=(), ensemble_statistic=DEFAULT_STATISTIC, randomize={}) if self.ensemble else self

    def with_values(self, **dotted: Any) -> TwinPhysics:
        """These physics with ``{"ax18.latency_s": 0.004, "servo": "ax18", ...}`` replaced (what a fit varies)."""
        out = self
        for key, value in dotted.items():
            section, _, name = key.partition(".")
            if not name:
                out = replace(out, **{section: value})
            else:
                out = replace(out, **{section: replace(getattr(out, section), **{name: value})})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The file's document: the ensemble keys only when there is one (a single twin's file holds no ensemble keys)."""
        out = {"version": VERSION, **_unchanged_keys(asdict(replace(self, ensemble=())))}
        del out["ensemble"], out["ensemble_statistic"], out["randomize"]
        if self.ensemble:
            out["ensemble_statistic"] = self.ensemble_statistic
            if self.randomize:
                out["randomize"] = dict(self.randomize)
            out["ensemble"] = [_member_dict(m) for m in self.ensemble]
        return out


def _unchanged_keys(d: dict[str, Any]) -> dict[str, Any]:
    """A document without the keys added since files were first written, where they hold their no-op default
    (``ax18.gear_coulomb_nm`` 0): a twin without gear friction writes and stores what it did before, so files,
    sessions and study folders made before it compare equal."""
    if d["ax18"]["gear_coulomb_nm"] == 0.0:
        d["ax18"] = {k: v for k, v in d["ax18"].items() if k != "gear_coulomb_nm"}
    return d


def _member_dict(m: TwinPhysics) -> dict[str, Any]:
    d = _unchanged_keys(asdict(m))
    del d["ensemble"], d["ensemble_statistic"], d["randomize"]
    if not d["fit"]:
        del d["fit"]
    return d




def parse_statistic(text: str, source: str = "ensemble_statistic") -> tuple[str, float]:
    """``("mean", k)`` for "mean" (k 0) / "mean-std" (k 1) / "mean-2std", or ``("quantile", q)`` for "q25" (q 0.25); else a ``PhysicsError``."""
    m = _STATISTIC.fullmatch(text.replace(" ", "")) if isinstance(text, str) else None
    if m is None:
        raise PhysicsError(
            f"{source}: {text!r} is not a statistic of the members' fitnesses",
            'give "mean", "mean-std", "mean-2std" (mean minus k standard deviations) or "q25" (the 25 % quantile)',
        )
    if m["q"] is not None:
        return "quantile", int(m["q"]) / 100.0
    return "mean", (0.0 if "std" not in text else float(m["k"] or 1.0))


def ensemble_fitness(values: np.ndarray, statistic: str = DEFAULT_STATISTIC) -> float:
    """One fitness from the members' (K,): the mean minus k population standard deviations, or a lower quantile (linear)."""
    v = np.asarray(values, dtype=float)
    kind, k = parse_statistic(statistic)
    if kind == "quantile":
        return float(np.quantile(v, k))
    return float(v.mean() - k * v.std()) if k else float(v.mean())


# Domain randomization ([randomize]): each member multiplies these constants by exp(scale * spread * N(0, 1)), clipped to
# RANGES; a constant at 0 stays 0. The spreads are what a lab without logs does not know about its rig (docs/twin.md).
RANDOMIZE_SPREADS: dict[str, float] = {
    "stiff.position_gain": 0.5, "ax18.compliance_slope_ticks": 0.4, "ax18.punch_fraction": 0.4, "ax18.latency_s": 0.4,
    "masses.body_scale": 0.2, "masses.thigh_scale": 0.15, "masses.shank_scale": 0.15, "masses.foot_scale": 0.2,
    "contact.ground_friction": 0.3, "hub.yaw_coulomb_nm": 0.5, "servo_model.damping_nm_s": 0.25, "servo_model.armature_kg_m2": 0.3,
}
RANDOMIZE_STREAM = 0xD0D0  # the draws' stream: np.random.default_rng([seed, RANDOMIZE_STREAM])


def randomized(base: TwinPhysics, members: int, seed: int = 0, scale: float = 1.0) -> tuple[TwinPhysics, ...]:
    """``members`` twins drawn around ``base`` (its own constants the first), seeded: the ensemble of a ``[randomize]`` table."""
    rng = np.random.default_rng([seed, RANDOMIZE_STREAM])
    centre = base.centre()
    out = [centre]
    for _ in range(members - 1):
        values = {}
        for key, spread in RANDOMIZE_SPREADS.items():
            section, _, name = key.partition(".")
            v = getattr(getattr(centre, section), name)
            z = float(rng.standard_normal())
            if v:
                lo, hi = RANGES[key]
                values[key] = float(min(max(v * math.exp(scale * spread * z), lo), hi))
        out.append(centre.with_values(**values))
    return tuple(out)


def check_ensemble(p: TwinPhysics, source: str = "twin physics") -> None:
    if not p.ensemble:
        return
    if len(p.ensemble) < 2:
        raise PhysicsError(f"{source}: [[ensemble]] has {len(p.ensemble)} member: an ensemble needs K >= 2", "add members, or drop [[ensemble]] for one twin")
    for k, m in enumerate(p.ensemble, 1):
        if m.ensemble:
            raise PhysicsError(f"{source}: [[ensemble]] member {k} has an ensemble of its own", "members are single twins")
    parse_statistic(p.ensemble_statistic, f"{source}: ensemble_statistic")


# (section.key) -> (low, high): the physically sensible range; values outside are refused
RANGES: dict[str, tuple[float, float]] = {
    "stiff.position_gain": (1e-3, 10.0), "stiff.velocity_gain": (0.0, 10.0),
    "ax18.compliance_margin_ticks": (0.0, 254.0), "ax18.compliance_slope_ticks": (1.0, 254.0), "ax18.punch_fraction": (0.0, 1.0),
    "ax18.backlash_deg": (0.0, 10.0), "ax18.latency_s": (0.0, 0.1), "ax18.gear_coulomb_nm": (0.0, 1.0),
    "masses.body_scale": (0.1, 10.0), "masses.beam_scale": (0.1, 10.0), "masses.thigh_scale": (0.1, 10.0),
    "masses.shank_scale": (0.1, 10.0), "masses.foot_scale": (0.1, 10.0),
    "contact.ground_friction": (0.01, 5.0), "contact.contact_stiffness": (0.0, 1e8), "contact.contact_damping": (0.0, 1e6),
    "hub.yaw_coulomb_nm": (0.0, 5.0), "hub.yaw_viscous_nm_s": (0.0, 5.0), "hub.pitch_coulomb_nm": (0.0, 5.0),
    "servo_model.armature_kg_m2": (0.0, 0.1), "servo_model.damping_nm_s": (0.0, 5.0),
    "noise.position_ticks": (0.0, 20.0),
    "variation.ground_friction": (0.0, 1.0), "variation.hub_friction": (0.0, 2.0), "variation.servo_warmth": (0.0, 0.5),
    "variation.seed": (0, 2**63 - 1),
}


def check_physics(p: TwinPhysics, source: str = "twin physics") -> None:
    if p.servo not in SERVO_LAWS:
        raise PhysicsError(f"{source}: servo: {p.servo!r} is not one of {', '.join(SERVO_LAWS)}")
    for key, (lo, hi) in RANGES.items():
        section, _, name = key.partition(".")
        v = getattr(getattr(p, section), name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
            raise PhysicsError(f"{source}: [{section}].{name}: {v!r} is outside [{lo:g}, {hi:g}]")


def parse_physics(data: dict[str, Any], source: str) -> TwinPhysics:
    """Validate a parsed TOML document into ``TwinPhysics``: unknown keys refused, types and ranges checked."""
    data = dict(data)
    version = data.pop("version", VERSION)
    if version != VERSION:
        raise PhysicsError(f"{source}: version must be {VERSION}, got {version!r}")
    members_data, statistic, randomize = data.pop("ensemble", None), data.pop("ensemble_statistic", None), data.pop("randomize", None)
    single = _parse_single(data, source)
    if members_data is None and randomize is None:
        if statistic is not None:
            raise PhysicsError(f"{source}: ensemble_statistic without [[ensemble]] members", "add the members, or drop the key")
        return single
    extra: dict[str, Any] = {}
    if statistic is not None:
        if not isinstance(statistic, str):
            raise PhysicsError(f"{source}: ensemble_statistic must be a string such as \"mean-std\"")
        parse_statistic(statistic, f"{source}: ensemble_statistic")
        extra["ensemble_statistic"] = statistic
    if randomize is not None:
        extra["randomize"] = _check_randomize(randomize, source)
    if members_data is None:
        r = extra["randomize"]
        members = randomized(single, r["members"], r["seed"], r["scale"])
    else:
        if not isinstance(members_data, list) or not all(isinstance(m, dict) for m in members_data):
            raise PhysicsError(f"{source}: ensemble must be an array of tables ([[ensemble]]), each a twin")
        members_list = []
        for k, m in enumerate(members_data, 1):
            if "ensemble" in m or "randomize" in m or "ensemble_statistic" in m:
                raise PhysicsError(f"{source}: [[ensemble]] member {k} has ensemble keys of its own", "members are single twins")
            members_list.append(_parse_single(dict(m), f"{source}: [[ensemble]] member {k}"))
        members = tuple(members_list)
    try:
        return replace(single, ensemble=members, **extra)
    except PhysicsError as exc:
        raise PhysicsError(str(exc.message).replace("twin physics", source, 1), exc.hint) from None


def _check_randomize(value: Any, source: str) -> dict[str, Any]:
    """The [randomize] table: members (>= 2), seed (>= 0), scale (>= 0, on RANDOMIZE_SPREADS)."""
    if not isinstance(value, dict):
        raise PhysicsError(f"{source}: [randomize] must be a table (members, seed, scale)")
    bad = sorted(set(value) - {"members", "seed", "scale"})
    if bad:
        raise PhysicsError(f"{source}: [randomize]: unknown key {bad[0]!r}; known keys: members, seed, scale")
    members, seed, scale = value.get("members", 5), value.get("seed", 0), value.get("scale", 1.0)
    if isinstance(members, bool) or not isinstance(members, int) or members < 2:
        raise PhysicsError(f"{source}: [randomize].members: {members!r}: an ensemble needs K >= 2 members", "members = 5, say")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise PhysicsError(f"{source}: [randomize].seed: {seed!r} must be an integer >= 0")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and 0 <= scale <= 10):
        raise PhysicsError(f"{source}: [randomize].scale: {scale!r} must be a number in [0, 10] (1 = the stated spreads)")
    return {"members": members, "seed": seed, "scale": float(scale)}


def _parse_single(data: dict[str, Any], source: str) -> TwinPhysics:
    """One twin's tables (no ensemble keys) into ``TwinPhysics``."""
    data.pop("version", None)
    sections = {f.name: f for f in fields(TwinPhysics) if f.name not in ("ensemble", "ensemble_statistic", "randomize")}
    unknown = sorted(set(data) - set(sections))
    if unknown:
        raise PhysicsError(f"{source}: unknown key {unknown[0]!r}{did_you_mean(unknown[0], sections)}; known: {', '.join(sorted(sections))}")
    values: dict[str, Any] = {}
    for name, value in data.items():
        if name == "servo":
            if not isinstance(value, str):
                raise PhysicsError(f"{source}: servo must be a string ({' or '.join(SERVO_LAWS)})")
            values[name] = value
        elif name == "fit":
            if not isinstance(value, dict):
                raise PhysicsError(f"{source}: [fit] must be a table")
            values[name] = value
        else:
            cls = type(getattr(TwinPhysics(), name))
            if not isinstance(value, dict):
                raise PhysicsError(f"{source}: [{name}] must be a table")
            known = {f.name: f for f in fields(cls)}
            bad = sorted(set(value) - set(known))
            if bad:
                raise PhysicsError(f"{source}: [{name}]: unknown key {bad[0]!r}{did_you_mean(bad[0], known)}; known keys: {', '.join(sorted(known))}")
            for key, v in value.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise PhysicsError(f"{source}: [{name}].{key}: must be a number, got {v!r}")
            values[name] = cls(**{k: (int(v) if k == "seed" else float(v)) for k, v in value.items()})
    try:
        return TwinPhysics(**values)
    except PhysicsError as exc:
        raise PhysicsError(str(exc).replace("twin physics", source, 1)) from None


def load_physics(path: str | Path, kind: str = "twin") -> TwinPhysics:
    """Read and validate a twin (or, ``kind="reality"``, a reality) file; a missing or broken file is a ``PhysicsError`` naming it."""
    path = Path(path)
    hint = (
        "give the file `hilgait twin fit` wrote, or leave --twin out for the default twin" if kind == "twin"
        else "give a physics file such as examples/reality/soft.toml, or leave --reality out for the default twin's physics"
    )
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PhysicsError(f"{kind} file {path}: cannot read it ({exc.strerror})", hint) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PhysicsError(f"{kind} file {path}: not valid TOML: {exc}") from None
    return parse_physics(data, str(path))


def save_physics(physics: TwinPhysics, path: str | Path) -> None:
    """Write ``physics`` to ``path`` atomically (validated by re-reading first; the previous file kept as .bak)."""
    text = "# hilgait twin physics (see docs/twin.md)\n" + tomli_w.dumps(physics.to_dict())
    parse_physics(tomllib.loads(text), str(path))
    write_atomic(path, text)


def physics_setting(physics: TwinPhysics) -> dict[str, Any]:
    """The physics as a session stores it (``SessionSettings.twin_physics``, JSON): {} for the default twin,
    else ``to_dict()`` made JSON-exact (a TOML date in ``[fit]`` becomes its text), so a file and its stored copy compare equal."""
    if physics == TwinPhysics():
        return {}
    return json.loads(json.dumps(physics.to_dict(), sort_keys=True, default=str))


def physics_from_setting(stored: dict[str, Any], source: str = "the session's twin physics") -> TwinPhysics:
    """The physics a session stored (``physics_setting``); {} is the default twin; validated like a file."""
    return TwinPhysics() if not stored else parse_physics(stored, source)


def is_varying(physics: TwinPhysics) -> bool:
    """True for a "reality" physics whose trials differ (per-trial variation or reading noise)."""
    v = physics.variation
    return bool(v.ground_friction or v.hub_friction or v.servo_warmth or physics.noise.position_ticks)


def describe_physics(physics: TwinPhysics) -> str:
    """One line: the servo law and what differs from the default twin."""
    base = TwinPhysics()
    diffs = []
    for section in ("stiff", "ax18", "masses", "contact", "hub", "servo_model", "noise", "variation"):
        if section in ("stiff", "ax18") and physics.servo != section:
            continue
        for f in fields(getattr(physics, section)):
            v, d = getattr(getattr(physics, section), f.name), getattr(getattr(base, section), f.name)
            if v != d:
                diffs.append(f"{section}.{f.name}={v:g}")
    text = f"{physics.servo} servo law" + (f", {', '.join(diffs)}" if diffs else ", default constants")
    return text + (f"; an ensemble of {len(physics.ensemble)} ({physics.ensemble_statistic})" if physics.ensemble else "")
