"""Which servo drives which joint, and how: the joint map as data (JSON).

Each joint: name, servo ID, direction (+1: joint angle grows with ticks, -1:
mounted mirrored), zero offset in ticks (the tick reading at joint angle 0,
minus 512) and limits in rad. Conversion, pure and paired::

    ticks = 512 + offset + direction * q / tick      (rounded)
    q     = direction * (ticks - 512 - offset) * tick

The default map for a morphology uses IDs 1..3 for the left hip/knee/ankle
and 4..6 for the right (1, 2, 4, 5 for nofoot), direction +1, offset 0, and
the morphology's limits.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from hilgait.errors import UserError
from hilgait.morphology import AX18_TICK_RAD, Morphology
from hilgait.robot.ax18 import CENTRE_TICK, MAX_TICK

FORMAT_VERSION = 1


def _read_only(a: np.ndarray) -> np.ndarray:
    """A cached per-joint array (computed once per joint map, on the driver's every-tick path): nobody may change it."""
    a.flags.writeable = False
    return a


class JointMapError(UserError):
    """A joint map (the user's JSON file, or one built from it) that cannot drive the robot; the message names the field."""


@dataclass(frozen=True)
class JointSpec:
    name: str
    id: int
    direction: int = 1
    zero_offset_ticks: int = 0
    lower: float = -1.0  # rad
    upper: float = 1.0  # rad


@dataclass(frozen=True)
class JointMap:
    """The joints in the morphology's order; vectorized conversions for one bus transaction."""

    morphology: str
    joints: tuple[JointSpec, ...]

    def __post_init__(self) -> None:
        ids = [j.id for j in self.joints]
        if len(set(ids)) != len(ids):
            raise JointMapError(f"joint map: servo IDs must be unique, got {ids}", "give each joint its own servo ID (`hilgait scan --port PORT` lists them)")
        for j in self.joints:
            where = f"joint map: joint {j.name!r}"
            if not 0 <= j.id <= 253:
                raise JointMapError(f"{where}: id {j.id} must be 0..253")
            if j.direction not in (1, -1):
                raise JointMapError(f"{where}: direction {j.direction} must be 1 or -1")
            if not j.lower < j.upper:
                raise JointMapError(f"{where}: lower {j.lower} rad must be below upper {j.upper} rad")
        lo, hi = self.tick_limits
        for j, a, b in zip(self.joints, lo, hi):
            if a < 0 or b > MAX_TICK:
                raise JointMapError(
                    f"joint map: joint {j.name!r}: limits [{j.lower:.3f}, {j.upper:.3f}] rad with offset "
                    f"{j.zero_offset_ticks} ticks fall outside the servo's 0..1023 ticks; narrow the limits or fix the offset"
                )

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(j.id for j in self.joints)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @cached_property
    def lower(self) -> np.ndarray:
        return _read_only(np.array([j.lower for j in self.joints]))

    @cached_property
    def upper(self) -> np.ndarray:
        return _read_only(np.array([j.upper for j in self.joints]))

    @cached_property
    def _dir(self) -> np.ndarray:
        return _read_only(np.array([j.direction for j in self.joints]))

    @cached_property
    def _off(self) -> np.ndarray:
        return _read_only(np.array([j.zero_offset_ticks for j in self.joints]))

    @cached_property
    def tick_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(CW, CCW) limits in ticks: the innermost ticks whose angles are within [lower, upper]."""
        a = CENTRE_TICK + self._off + self._dir * self.lower / AX18_TICK_RAD
        b = CENTRE_TICK + self._off + self._dir * self.upper / AX18_TICK_RAD
        return _read_only(np.ceil(np.minimum(a, b) - 1e-9).astype(int)), _read_only(np.floor(np.maximum(a, b) + 1e-9).astype(int))

    def to_ticks(self, q: np.ndarray, clamp: bool = True) -> np.ndarray:
        """Joint angles (rad) -> ticks, clamped to the CW/CCW tick limits (or, unclamped, to 0..1023)."""
        t = np.round(CENTRE_TICK + self._off + self._dir * np.asarray(q, dtype=float) / AX18_TICK_RAD)
        lo, hi = self.tick_limits if clamp else (0, MAX_TICK)
        return np.clip(t, lo, hi).astype(int)

    def to_rad(self, ticks: np.ndarray) -> np.ndarray:
        """Present ticks -> joint angles (rad)."""
        return self._dir * (np.asarray(ticks, dtype=float) - CENTRE_TICK - self._off) * AX18_TICK_RAD

    def servo_sign(self) -> np.ndarray:
        """+1/-1 per joint: multiply a servo-frame rate or torque (CCW positive) to get the joint's."""
        return self._dir.astype(float)

    def to_dict(self) -> dict:
        return {
            "format": FORMAT_VERSION,
            "morphology": self.morphology,
            "joints": [
                {"name": j.name, "id": j.id, "direction": j.direction, "zero_offset_ticks": j.zero_offset_ticks, "lower_rad": j.lower, "upper_rad": j.upper}
                for j in self.joints
            ],
        }

    def check_for(self, morph: Morphology) -> None:
        """The map must name exactly the morphology's joints, in its order."""
        if self.names != morph.joint_names:
            raise JointMapError(
                f"joint map for {self.morphology!r} names {list(self.names)}; morphology {morph.name!r} needs {list(morph.joint_names)}",
                f"use a joint map made for {morph.name}, or the morphology the map is for",
            )


def default_joint_map(morph: Morphology) -> JointMap:
    """IDs 1..3 left hip/knee/ankle, 4..6 right; direction +1, offset 0, the morphology's limits."""
    per_leg = morph.joints_per_leg
    joints = []
    for k, (name, lim) in enumerate(zip(morph.joint_names, morph.limits)):
        side, part = divmod(k, per_leg)
        joints.append(JointSpec(name, 1 + 3 * side + part, 1, 0, lim.lower, lim.upper))
    return JointMap(morph.name, tuple(joints))


_FIELDS: dict[str, type | tuple[type, ...]] = {
    "name": str, "id": int, "direction": int, "zero_offset_ticks": int, "lower_rad": (int, float), "upper_rad": (int, float),
}


def joint_map_from_dict(data: object) -> JointMap:
    """Validate a parsed JSON joint map; every error names the field and the fix."""
    if not isinstance(data, dict):
        raise JointMapError("joint map: expected a JSON object with 'format', 'morphology' and 'joints'")
    if data.get("format") != FORMAT_VERSION:
        raise JointMapError(f"joint map: 'format' must be {FORMAT_VERSION}, got {data.get('format')!r}")
    if not isinstance(data.get("morphology"), str):
        raise JointMapError("joint map: 'morphology' must be a string (nofoot, static or active)")
    joints = data.get("joints")
    if not isinstance(joints, list) or not joints:
        raise JointMapError("joint map: 'joints' must be a non-empty list")
    specs = []
    for i, j in enumerate(joints):
        if not isinstance(j, dict):
            raise JointMapError(f"joint map: joints[{i}] must be an object")
        for key, kind in _FIELDS.items():
            if key not in j:
                raise JointMapError(f"joint map: joints[{i}] is missing {key!r}")
            if isinstance(j[key], bool) or not isinstance(j[key], kind):
                raise JointMapError(f"joint map: joints[{i}].{key} = {j[key]!r} has the wrong type")
        extra = set(j) - set(_FIELDS)
        if extra:
            raise JointMapError(f"joint map: joints[{i}] has unknown fields {sorted(extra)}")
        specs.append(JointSpec(j["name"], j["id"], j["direction"], j["zero_offset_ticks"], float(j["lower_rad"]), float(j["upper_rad"])))
    return JointMap(data["morphology"], tuple(specs))


def load_joint_map(path: str | Path) -> JointMap:
    """Read and validate a JSON joint map; a missing, unreadable or wrong file is a ``JointMapError``."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise JointMapError(f"joint map {path}: cannot read it ({exc.strerror})", "fix the path given to --joint-map (or [rig].joint_map)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise JointMapError(f"joint map {path}: not valid JSON ({exc})") from None
    return joint_map_from_dict(data)


def save_joint_map(jmap: JointMap, path: str | Path) -> None:
    Path(path).write_text(json.dumps(jmap.to_dict(), indent=2) + "\n")
