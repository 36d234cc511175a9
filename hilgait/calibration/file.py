"""The calibration file: one versioned TOML file, every section optional, validated on load.

Read with ``tomllib``, written with ``tomli-w``, atomically (temp file, fsync,
rename; the previous file kept as ``.bak``): a crash or a full disk never
destroys an hour of calibration. Errors name the file, the field and the fix. See
docs/calibration.md for the format field by field.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from hilgait.atomic import write_atomic
from hilgait.errors import UserError
from hilgait.robot.camera_model import CameraCal, MarkerCal

VERSION = 1
DEFAULT_PATH = "calibration.toml"


class CalibrationError(UserError):
    """The calibration file is missing, unreadable, or a field is wrong."""


@dataclass(frozen=True)
class HubCal:
    path_radius: float = 0.55  # m, hub axis to the body centre
    counts_per_lap: float | None = None  # encoder counts per forward lap (signed)


@dataclass(frozen=True)
class JointsCal:
    morphology: str
    names: tuple[str, ...]
    offsets: tuple[float, ...]  # rad: servo reading minus true angle at the known pose


@dataclass(frozen=True)
class Calibration:
    version: int = VERSION
    hub: HubCal = HubCal()
    camera: CameraCal | None = None
    marker: MarkerCal = MarkerCal()
    joints: JointsCal | None = None

    def require_camera(self) -> CameraCal:
        if self.camera is None:
            raise CalibrationError("the calibration has no [camera] section: run `hilgait calibrate camera --images DIR` first")
        return self.camera

    def require_circle(self) -> MarkerCal:
        if self.marker.centre is None:
            raise CalibrationError("the calibration has no marker circle ([marker].centre): run `hilgait calibrate hub --video FILE` first")
        return self.marker

    def require_counts(self) -> float:
        if self.hub.counts_per_lap is None:
            raise CalibrationError("the calibration has no [hub].counts_per_lap: run `hilgait calibrate hub --encoder PORT --laps N` first")
        return self.hub.counts_per_lap


# -- validation -------------------------------------------------------------------
def _num(where: str, v: object, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise CalibrationError(f"{where} must be a finite {'positive ' if positive else ''}number, got {v!r}")
    return float(v)


def _vec(where: str, v: object, n: int | None = None) -> tuple[float, ...]:
    if not isinstance(v, list) or (n is not None and len(v) != n):
        raise CalibrationError(f"{where} must be a list of {n or 'some'} numbers, got {v!r}")
    return tuple(_num(f"{where}[{i}]", x) for i, x in enumerate(v))


def _unit(where: str, v: object) -> tuple[float, float, float]:
    u = _vec(where, v, 3)
    if abs(math.hypot(*u) - 1.0) > 1e-6:
        raise CalibrationError(f"{where} must be a unit vector, got length {math.hypot(*u):.6f}")
    return u  # type: ignore[return-value]


def _section(src: str, data: dict, name: str, cls: type) -> Any:
    raw = data.get(name)
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise CalibrationError(f"{src}: [{name}] must be a table")
    known = {f.name for f in fields(cls)}
    extra = set(raw) - known
    if extra:
        raise CalibrationError(f"{src}: unknown field(s) {', '.join(sorted(f'[{name}].{k}' for k in extra))}; valid: {', '.join(sorted(known))}")
    w = lambda k: f"{src}: [{name}].{k}"  # noqa: E731
    try:
        if cls is HubCal:
            cpl = raw.get("counts_per_lap")
            cpl = None if cpl is None else _num(w("counts_per_lap"), cpl)
            if cpl is not None and abs(cpl) < 1:
                raise CalibrationError(f"{w('counts_per_lap')} must have |value| >= 1, got {cpl}")
            return HubCal(path_radius=_num(w("path_radius"), raw.get("path_radius", 0.55), positive=True), counts_per_lap=cpl)
        if cls is CameraCal:
            m = raw["matrix"]
            if not isinstance(m, list) or len(m) != 3:
                raise CalibrationError(f"{w('matrix')} must be 3 rows of 3 numbers")
            matrix = tuple(_vec(f"{w('matrix')}[{i}]", row, 3) for i, row in enumerate(m))
            if matrix[0][0] <= 0 or matrix[1][1] <= 0 or matrix[2] != (0.0, 0.0, 1.0):
                raise CalibrationError(f"{w('matrix')} must be [[fx,0,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0")
            dist = _vec(w("distortion"), raw["distortion"])
            if len(dist) not in (4, 5, 8, 12, 14):
                raise CalibrationError(f"{w('distortion')} must have 4, 5, 8, 12 or 14 OpenCV coefficients, got {len(dist)}")
            width, height = (int(_num(w(k), raw[k], positive=True)) for k in ("width", "height"))
            rms, latency = _num(w("rms_px"), raw["rms_px"]), _num(w("latency"), raw.get("latency", 0.0))
            return CameraCal(width, height, matrix, dist, rms, latency)
        if cls is MarkerCal:
            import cv2

            d = raw.get("dictionary", "DICT_4X4_50")
            if not isinstance(d, str) or not d.startswith("DICT_") or not hasattr(cv2.aruco, d):
                raise CalibrationError(f"{w('dictionary')} must name an OpenCV ArUco dictionary such as DICT_4X4_50, got {d!r}")
            mid = raw.get("id", 0)
            if not isinstance(mid, int) or isinstance(mid, bool) or mid < 0:
                raise CalibrationError(f"{w('id')} must be a marker id >= 0, got {mid!r}")
            geo = {k: raw.get(k) for k in ("centre", "normal", "zero", "radius")}
            if any(v is not None for v in geo.values()) and any(v is None for v in geo.values()):
                raise CalibrationError(f"{src}: [marker] needs all of centre, normal, zero, radius or none of them")
            circle: dict[str, Any] = {}
            if geo["centre"] is not None:
                circle = dict(
                    centre=_vec(w("centre"), geo["centre"], 3), normal=_unit(w("normal"), geo["normal"]),
                    zero=_unit(w("zero"), geo["zero"]), radius=_num(w("radius"), geo["radius"], positive=True),
                    rms=None if raw.get("rms") is None else _num(w("rms"), raw["rms"]),
                )
            return MarkerCal(dictionary=d, id=mid, size=_num(w("size"), raw.get("size", 0.10), positive=True), **circle)
        if cls is JointsCal:
            names = raw["names"]
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise CalibrationError(f"{w('names')} must be a list of joint names")
            offsets = _vec(w("offsets"), raw["offsets"], len(names))
            morph = raw["morphology"]
            if not isinstance(morph, str):
                raise CalibrationError(f"{w('morphology')} must be a string")
            return JointsCal(morph, tuple(names), offsets)
    except KeyError as exc:
        raise CalibrationError(f"{src}: [{name}] is missing the field {exc.args[0]!r}") from None
    raise AssertionError(cls)


def parse_calibration(data: dict, src: str = "calibration") -> Calibration:
    """Validate a parsed TOML document into a ``Calibration``."""
    version = data.get("version")
    if version != VERSION:
        raise CalibrationError(f"{src}: version must be {VERSION}, got {version!r} (re-run `hilgait calibrate`)")
    extra = set(data) - {"version", "hub", "camera", "marker", "joints"}
    if extra:
        raise CalibrationError(f"{src}: unknown section(s) {', '.join(sorted(extra))}")
    return Calibration(
        version=VERSION,
        hub=_section(src, data, "hub", HubCal) or HubCal(),
        camera=_section(src, data, "camera", CameraCal),
        marker=_section(src, data, "marker", MarkerCal) or MarkerCal(),
        joints=_section(src, data, "joints", JointsCal),
    )


def calibration_from_text(text: str, src: str) -> Calibration:
    """A calibration from its TOML text (the copy a session journal keeps), validated like a file."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{src} is not valid TOML: {exc}") from None
    return parse_calibration(data, src)


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file; a missing or broken file is a ``CalibrationError``."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"calibration file {path} does not exist: create it with `hilgait calibrate ... --out {path}`") from None
    except OSError as exc:  # a directory, no permission, ...
        raise CalibrationError(f"calibration file {path}: cannot read it ({exc.strerror})", "give the path of a calibration TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"calibration file {path} is not valid TOML: {exc}") from None
    return parse_calibration(data, str(path))


# -- writing --------------------------------------------------------------------------
def _plain(v: object) -> object:
    """numpy scalars and tuples as the plain numbers and lists TOML writes."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def dumps(cal: Calibration) -> str:
    """The calibration as TOML text (tomli-w), sections in a fixed order, unset values left out."""
    doc: dict[str, object] = {"version": cal.version}
    for name in ("hub", "camera", "marker", "joints"):
        section = getattr(cal, name)
        if section is not None:
            doc[name] = {k: _plain(v) for k, v in asdict(section).items() if v is not None}
    return "# hilgait calibration (see docs/calibration.md)\n" + tomli_w.dumps(doc)


def save_calibration(cal: Calibration, path: str | Path, backup: bool = True) -> None:
    """Write ``cal`` to ``path`` atomically, the previous file kept as ``<path>.bak`` (validated by re-parsing first).

    ``backup=False`` for a file hilgait generates anew each time (the rehearsal's): nothing of the user's to keep.
    """
    text = dumps(cal)
    parse_calibration(tomllib.loads(text), str(path))
    try:
        write_atomic(path, text, backup=backup)
    except OSError as exc:
        raise CalibrationError(
            f"cannot write the calibration file {path} ({exc.strerror})",
            "give an --out in a directory that exists and you may write to",
        ) from None


def update_calibration(path: str | Path, **sections: Any) -> Calibration:
    """Replace some sections of the file at ``path`` (created if missing) and write it back."""
    path = Path(path)
    cal = load_calibration(path) if path.exists() else Calibration()
    cal = replace(cal, **sections)
    save_calibration(cal, path)
    return cal
