"""A trial's log: what the robot was told and what it did, tick by tick, and the trial's context.

``TickRecorder`` fills per-tick arrays as the runner (or the sync loop) walks
a trial; ``TrialRecord`` is the result, saved as a sidecar ``.npz`` per trial
in the session folder (``<session>/logs/trial-<id>.npz``, float32,
compressed, read with ``allow_pickle=False``) and exchanged with other rigs as
a CSV per trial plus a JSON header (docs/trial-logs.md). ``twin fit`` replays
the goals on the twin and compares the positions and the hub distance.

Per tick ``k`` (K ticks of the warm-up and scored periods; the move into the
start pose is not logged, the replay starts at rest at the logged start pose):

* ``t[k]``: s since tick 0, when the goal of tick ``k`` was written (the last
  tick writes none: its tick start);
* ``goal[k, j]``: rad, the goal written to joint ``j`` (clipped to its limits;
  NaN: none written);
* ``q[k, j]``, ``q_t[k, j]``: rad and s, each position read in tick ``k`` at its
  own time; NaN where joint ``j`` was not read in that tick (a bus read round
  robin), never the previous value repeated;
* ``load[k, j]``: N m, signed, where a load was read in that tick (else NaN);
* ``arc``, ``arc_t``, ``arc_sigma``, ``pitch``: the hub odometer's reading used
  in that tick (m, s, m 1-sigma, rad).

Telemetry snapshots (about 1 Hz): ``tel_t`` (s), ``temperature_c`` and
``voltage_v`` (per servo). The context (``header``, JSON): the morphology and
its joint names, the genome, the trial settings, the ticks expected, the
result, the calibration's digest, where the trial came from.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.controller import GaitTiming
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.trial.plan import TrialConfig

FORMAT = "hilgait-trial-log"
VERSION = 1
TICK_ARRAYS = ("t", "arc", "arc_t", "arc_sigma", "pitch")  # (K,)
JOINT_ARRAYS = ("goal", "q", "q_t", "load")  # (K, J)
TELEMETRY_ARRAYS = ("temperature_c", "voltage_v")  # (M, J), with tel_t (M,)
CSV_COLUMNS = ("t", "arc", "arc_t", "arc_sigma", "pitch")


class LogError(UserError):
    """A trial log that cannot be used: the message names the file and what is wrong."""


def trial_settings(config: TrialConfig) -> dict[str, Any]:
    """The trial settings a log is scored and replayed with (JSON)."""
    return {
        "periods": config.periods, "warmup_periods": config.warmup_periods, "tick_hz": config.tick_hz,
        "gait_period": config.timing.period, "duty": config.timing.duty,
    }


def expected_ticks(config: TrialConfig) -> int:
    """Ticks a complete trial logs: the warm-up and scored periods, both ends included."""
    return (config.warmup_periods + config.periods) * config.ticks_per_period + 1


@dataclass(frozen=True, eq=False)
class TrialRecord:
    """One trial's per-tick arrays (float32 on disk) and its context (``header``, JSON-able)."""

    header: dict[str, Any]
    t: np.ndarray
    goal: np.ndarray
    q: np.ndarray
    q_t: np.ndarray
    load: np.ndarray
    arc: np.ndarray
    arc_t: np.ndarray
    arc_sigma: np.ndarray
    pitch: np.ndarray
    tel_t: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.float32))
    temperature_c: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.float32))
    voltage_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.float32))

    # -- context -------------------------------------------------------------
    @property
    def ticks(self) -> int:
        return len(self.t)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.header["joints"])

    @property
    def morphology(self) -> str:
        return str(self.header["morphology"])

    @property
    def genome(self) -> np.ndarray | None:
        g = self.header.get("genome")
        return None if g is None else np.asarray(g, dtype=float)

    @property
    def valid(self) -> bool:
        return bool(self.header.get("valid", True))

    def trial_config(self) -> TrialConfig:
        """The trial settings the log was walked with."""
        s = self.header["trial"]
        timing = GaitTiming(float(s["gait_period"]), float(s["duty"]))
        return TrialConfig(periods=int(s["periods"]), warmup_periods=int(s["warmup_periods"]), tick_hz=float(s["tick_hz"]), timing=timing)

    @property
    def measured_speed(self) -> float:
        """m/s over the scored periods: the journaled result, else from the logged arc at the period boundaries."""
        result = self.header.get("result") or {}
        if result.get("speed") is not None:
            return float(result["speed"])
        d = self.period_distance()
        cfg = self.trial_config()
        return float(np.sum(d) / (cfg.periods * cfg.timing.period))

    def boundaries(self) -> np.ndarray:
        """Tick indices of the scored periods' boundaries (periods + 1 of them)."""
        cfg = self.trial_config()
        n = cfg.ticks_per_period
        return cfg.warmup_periods * n + np.arange(cfg.periods + 1) * n

    def period_distance(self) -> np.ndarray:
        """m, the logged hub arc walked in each scored period."""
        b = self.boundaries()
        arc = self.arc.astype(float)
        return np.diff(arc[b])

    def start_pose(self) -> np.ndarray:
        """rad, the pose the walking started from: tick 0's reading, its goal where a joint was not read."""
        q0 = self.q[0].astype(float)
        return np.where(np.isfinite(q0), q0, self.goal[0].astype(float))

    def with_header(self, **values: Any) -> TrialRecord:
        return replace(self, header={**self.header, **values})

    def arrays(self) -> dict[str, np.ndarray]:
        names = (*TICK_ARRAYS, *JOINT_ARRAYS, "tel_t", *TELEMETRY_ARRAYS)
        return {k: np.asarray(getattr(self, k), dtype=np.float32) for k in names}


class TickRecorder:
    """Fills a ``TrialRecord``'s arrays tick by tick; ``record`` keeps the ticks filled so far (a stopped trial's too)."""

    def __init__(self, joint_names: tuple[str, ...], ticks: int, lower: np.ndarray | None = None, upper: np.ndarray | None = None) -> None:
        self.joint_names = tuple(joint_names)
        j = len(self.joint_names)
        self._lower = np.full(j, -np.inf) if lower is None else np.asarray(lower, dtype=float)
        self._upper = np.full(j, np.inf) if upper is None else np.asarray(upper, dtype=float)
        nan = np.float32(np.nan)
        self.t = np.full(ticks, nan, dtype=np.float32)
        self.arc, self.arc_t, self.arc_sigma, self.pitch = (np.full(ticks, nan, dtype=np.float32) for _ in range(4))
        self.goal, self.q, self.q_t, self.load = (np.full((ticks, j), nan, dtype=np.float32) for _ in range(4))
        self.tel: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.t0 = math.nan
        self.filled = 0

    def start(self, t0: float) -> None:
        """Tick 0 starts at ``t0`` on the robot's clock: logged times are relative to it."""
        self.t0 = t0

    def read(self, k: int, t: float, position: np.ndarray, read_t: np.ndarray | float, effort: np.ndarray) -> None:
        """Tick ``k``'s joint reading: positions (NaN: not read), each one's read time, loads where read."""
        self.q[k] = position
        self.q_t[k] = np.where(np.isfinite(position), np.asarray(read_t, dtype=float) - self.t0, np.nan)
        self.load[k] = effort
        self.t[k] = t - self.t0
        self.filled = max(self.filled, k + 1)

    def loads(self, k: int, load: np.ndarray) -> None:
        """Loads read outside the joint reading in tick ``k`` (telemetry round robin): NaN where none."""
        have = np.isfinite(load)
        self.load[k, have] = load[have]

    def hub(self, k: int, t: float, arc: float, sigma: float, pitch: float) -> None:
        self.arc[k], self.arc_t[k], self.arc_sigma[k], self.pitch[k] = arc, t - self.t0, sigma, pitch

    def wrote(self, k: int, t: float, goal: np.ndarray) -> None:
        """The goal written in tick ``k`` at time ``t`` (the tick's logged time)."""
        self.goal[k] = np.clip(goal, self._lower, self._upper)
        self.t[k] = t - self.t0

    def telemetry(self, t: float, temperature_c: np.ndarray, voltage_v: np.ndarray) -> None:
        """A telemetry snapshot at ``t`` on the robot's clock (the move into the start pose included: negative times)."""
        self.tel.append((t, np.asarray(temperature_c, dtype=float), np.asarray(voltage_v, dtype=float)))

    def record(self, header: dict[str, Any]) -> TrialRecord:
        n, j = self.filled, len(self.joint_names)
        tel_t = np.array([x[0] - self.t0 for x in self.tel], dtype=np.float32)
        temps = np.array([x[1] for x in self.tel], dtype=np.float32).reshape(-1, j)
        volts = np.array([x[2] for x in self.tel], dtype=np.float32).reshape(-1, j)
        return TrialRecord(
            header={"format": FORMAT, "version": VERSION, "joints": list(self.joint_names), **header, "ticks": n},
            t=self.t[:n].copy(), goal=self.goal[:n].copy(), q=self.q[:n].copy(), q_t=self.q_t[:n].copy(), load=self.load[:n].copy(),
            arc=self.arc[:n].copy(), arc_t=self.arc_t[:n].copy(), arc_sigma=self.arc_sigma[:n].copy(), pitch=self.pitch[:n].copy(),
            tel_t=tel_t, temperature_c=temps, voltage_v=volts,
        )


def recorder_for(morph_name: str, config: TrialConfig) -> TickRecorder:
    """A recorder for a trial of ``config`` on the ``morph_name`` robot."""
    m = morphology(morph_name)
    return TickRecorder(m.joint_names, expected_ticks(config), np.asarray(m.lower), np.asarray(m.upper))


def trial_header(morph_name: str, config: TrialConfig, genome: np.ndarray | None) -> dict[str, Any]:
    """The context a runner knows: the morphology, the genome, the trial settings, the ticks a complete trial has."""
    return {
        "morphology": morph_name, "genome": None if genome is None else [float(x) for x in genome],
        "trial": trial_settings(config), "expected_ticks": expected_ticks(config),
    }


# -- files ------------------------------------------------------------------------
def save_npz(record: TrialRecord, path: str | Path) -> int:
    """Write the sidecar ``.npz`` (float32, compressed, no pickle) atomically; returns its size in bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    arrays: dict[str, Any] = {"header": np.array(json.dumps(record.header, allow_nan=True)), **record.arrays()}
    np.savez_compressed(buf, **arrays)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(buf.getbuffer())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return len(buf.getbuffer())


def load_npz(path: str | Path) -> TrialRecord:
    """Read a sidecar log (``allow_pickle=False``) and check it; a broken one is a ``LogError`` naming the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise LogError(f"trial log {path}: no such file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise LogError(f"trial log {path}: corrupt or truncated file ({type(exc).__name__}: {exc})", "re-export it, or leave it out") from None
    if "header" not in data:
        raise LogError(f"trial log {path}: no header: not a hilgait trial log")
    try:
        header = json.loads(str(data.pop("header")))
    except json.JSONDecodeError as exc:
        raise LogError(f"trial log {path}: the header is not JSON ({exc})") from None
    return check_record(_from_arrays(header, data, path), path)


def _from_arrays(header: Any, data: dict[str, np.ndarray], source: Path | str) -> TrialRecord:
    if not isinstance(header, dict):
        raise LogError(f"trial log {source}: the header must be a JSON object")
    missing = [k for k in (*TICK_ARRAYS, *JOINT_ARRAYS) if k not in data]
    if missing:
        raise LogError(f"trial log {source}: missing arrays {', '.join(missing)}")
    j = len(header.get("joints") or [])
    tel = {
        "tel_t": np.asarray(data.get("tel_t", np.zeros(0)), dtype=np.float32),
        **{k: np.asarray(data.get(k, np.zeros((0, j))), dtype=np.float32) for k in TELEMETRY_ARRAYS},
    }
    arrays = {k: np.asarray(data[k], dtype=np.float32) for k in (*TICK_ARRAYS, *JOINT_ARRAYS)}
    return TrialRecord(header=header, **arrays, **tel)


def check_record(r: TrialRecord, source: Path | str) -> TrialRecord:
    """Refuse a log that cannot be replayed: wrong format or version, shapes, the morphology's joints, too few ticks."""
    h = r.header
    if h.get("format") != FORMAT:
        raise LogError(f"trial log {source}: format {h.get('format')!r} is not {FORMAT!r}")
    if h.get("version") != VERSION:
        raise LogError(f"trial log {source}: version {h.get('version')!r}; this hilgait reads version {VERSION}")
    name = h.get("morphology")
    if name not in MORPHOLOGIES:
        raise LogError(f"trial log {source}: morphology {name!r} is not one of {', '.join(MORPHOLOGIES)}")
    joints = tuple(h.get("joints") or ())
    want = morphology(name).joint_names
    if joints != want:
        raise LogError(f"trial log {source}: joints {list(joints)} are not the {name} robot's {list(want)} (a log of another robot?)")
    try:
        cfg = r.trial_config()
    except (KeyError, TypeError, ValueError, UserError) as exc:
        raise LogError(f"trial log {source}: bad trial settings in the header ({exc})") from None
    k, j = len(r.t), len(joints)
    for name_ in TICK_ARRAYS:
        if getattr(r, name_).shape != (k,):
            raise LogError(f"trial log {source}: {name_} has shape {getattr(r, name_).shape}, expected ({k},)")
    for name_ in JOINT_ARRAYS:
        if getattr(r, name_).shape != (k, j):
            raise LogError(f"trial log {source}: {name_} has shape {getattr(r, name_).shape}, expected ({k}, {j})")
    m = len(r.tel_t)
    for name_ in TELEMETRY_ARRAYS:
        if getattr(r, name_).shape != (m, j):
            raise LogError(f"trial log {source}: {name_} has shape {getattr(r, name_).shape}, expected ({m}, {j})")
    if h.get("ticks") != k:
        raise LogError(f"trial log {source}: holds {k} ticks, its header says {h.get('ticks')}: truncated")
    if r.valid and k < expected_ticks(cfg):
        raise LogError(f"trial log {source}: a valid trial of {k} ticks; its settings need {expected_ticks(cfg)}: truncated")
    if k and not np.isfinite(r.t).all():
        raise LogError(f"trial log {source}: tick times must all be finite")
    if k > 1 and np.any(np.diff(r.t) < 0):
        raise LogError(f"trial log {source}: tick times go backwards")
    return r


# -- the exchange format: a CSV per trial and a JSON header ---------------------------------
def csv_columns(joints: tuple[str, ...]) -> list[str]:
    return [*CSV_COLUMNS, *(f"{a}.{j}" for a in JOINT_ARRAYS for j in joints)]


def _cell(x: np.float32) -> str:
    """The shortest text that reads back as the same float32; empty for NaN (missing)."""
    return str(x) if np.isfinite(x) else ""


def export_record(record: TrialRecord, folder: str | Path, stem: str) -> tuple[Path, Path]:
    """Write ``<stem>.json`` (the header and telemetry) and ``<stem>.csv`` (a row per tick; empty = missing)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    joints = record.joint_names
    a = record.arrays()
    head = {
        **record.header, "data": f"{stem}.csv",
        "telemetry": {"t": _list(a["tel_t"]), "temperature_c": _list(a["temperature_c"]), "voltage_v": _list(a["voltage_v"])},
    }
    hpath, cpath = folder / f"{stem}.json", folder / f"{stem}.csv"
    cols = [a[c][:, None] for c in CSV_COLUMNS] + [a[k] for k in JOINT_ARRAYS]
    table = np.concatenate(cols, axis=1) if record.ticks else np.zeros((0, len(csv_columns(joints))), dtype=np.float32)
    with open(cpath, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(csv_columns(joints))
        for row in table:
            w.writerow([_cell(x) for x in row])
    hpath.write_text(json.dumps(_no_nan(head), indent=1, allow_nan=False) + "\n")
    return hpath, cpath


def _no_nan(x: Any) -> Any:
    """Plain JSON: NaN and infinities become null."""
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_no_nan(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _list(a: np.ndarray) -> list:
    """float32 values as JSON numbers that read back exactly (None for NaN)."""
    return [None if not np.isfinite(x) else float(x) for x in a.ravel()] if a.ndim == 1 else [_list(r) for r in a]


def import_record(header_path: str | Path) -> TrialRecord:
    """Read an exchange-format log: the JSON header and the CSV it names; refused with the file named when broken."""
    hpath = Path(header_path)
    try:
        head = json.loads(hpath.read_text(encoding="utf-8"))
    except OSError as exc:
        raise LogError(f"trial log {hpath}: cannot read it ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise LogError(f"trial log {hpath}: not a JSON header ({exc})") from None
    if not isinstance(head, dict) or not isinstance(head.get("data"), str):
        raise LogError(f"trial log {hpath}: the header names no data file (\"data\": \"<name>.csv\")")
    cpath = hpath.parent / head.pop("data")
    telemetry = head.pop("telemetry", None) or {}
    joints = tuple(head.get("joints") or ())
    want = csv_columns(joints)
    try:
        with open(cpath, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise LogError(f"trial log {cpath}: cannot read it ({exc.strerror})") from None
    if not rows or rows[0] != want:
        raise LogError(f"trial log {cpath}: the first row must be the columns {','.join(want)}")
    short = next((i for i, row in enumerate(rows[1:], start=2) if len(row) != len(want)), None)
    if short is not None:  # a file cut mid-row (a full disk, a copy interrupted): name the line, not numpy's shape error
        raise LogError(f"trial log {cpath}: line {short} has {len(rows[short - 1])} of the {len(want)} columns (a truncated or edited file?)")
    try:
        table = np.array([[float(x) if x.strip() else np.nan for x in row] for row in rows[1:]], dtype=np.float64).reshape(-1, len(want))
    except ValueError as exc:
        raise LogError(f"trial log {cpath}: a row is not {len(want)} numbers ({exc})") from None
    table = table.astype(np.float32)
    data: dict[str, np.ndarray] = {c: table[:, i] for i, c in enumerate(CSV_COLUMNS)}
    j = len(joints)
    for i, k in enumerate(JOINT_ARRAYS):
        start = len(CSV_COLUMNS) + i * j
        data[k] = table[:, start : start + j]
    try:
        data["tel_t"] = np.array([np.nan if x is None else x for x in telemetry.get("t", [])], dtype=np.float32)
        for k in TELEMETRY_ARRAYS:
            data[k] = np.array([[np.nan if x is None else x for x in r] for r in telemetry.get(k, [])], dtype=np.float32).reshape(-1, j)
    except (TypeError, ValueError) as exc:
        raise LogError(f"trial log {hpath}: bad telemetry ({exc})") from None
    return check_record(_from_arrays(head, data, cpath), cpath)


def load_log(path: str | Path) -> TrialRecord:
    """A log in either form: a sidecar ``.npz`` or an exchange ``.json`` header (with its ``.csv``)."""
    path = Path(path)
    if path.suffix == ".npz":
        return load_npz(path)
    if path.suffix == ".json":
        return import_record(path)
    if path.suffix == ".csv":
        return import_record(path.with_suffix(".json"))
    raise LogError(f"trial log {path}: not a .npz sidecar or a .json/.csv exchange log")
