"""The rig and session config file (TOML), validated with errors that name the field.

Three tables, every key optional (defaults are what a first session on the
rig wants); unknown keys are errors, so a typo never silently falls back to a
default::

    [rig]       # where the robot is and how to talk to it
    [safety]    # thermal, voltage and load limits: the driver's ``SafetyPolicy``
    [session]   # optimizer, budget and trial settings

Loading writes nothing: a broken file raises ``ConfigError`` before any
session folder exists.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

from hilgait.morphology import MORPHOLOGIES
from hilgait.robot.safety import SafetyPolicy


class ConfigError(ValueError):
    """A config file that cannot be used; the message names the file, table and key."""


@dataclass(frozen=True)
class RigConfig:
    robot: str = "dynamixel"  # "dynamixel" (the rig) or "twin"
    morphology: str = "active"
    port: str = ""  # serial port of the servo bus, e.g. /dev/ttyUSB0
    baud: int = 1_000_000
    reply_margin_ms: float = 2.0  # extra wait for a servo's reply beyond wire time + latency timer (slow hosts, hubs)
    joint_map: str = ""  # JSON joint map; empty = the default map for the morphology
    calibration: str = ""  # calibration file; empty = uncalibrated defaults (0.55 m path radius)
    encoder_port: str = ""  # hub encoder's serial port; empty = no encoder
    camera: str = ""  # camera device index or video file; empty = no camera

    def check(self) -> None:
        _one_of("robot", self.robot, ("dynamixel", "twin"))
        _one_of("morphology", self.morphology, MORPHOLOGIES)
        _positive("baud", self.baud)
        _positive("reply_margin_ms", self.reply_margin_ms)


def check_safety(policy: SafetyPolicy) -> None:
    """The ``[safety]`` table is the driver's ``SafetyPolicy``; check its numbers hang together."""
    order = ("cool_c", "warm_c", "start_max_c", "stop_c")
    temps = [getattr(policy, k) for k in order] + [75.0]
    for i, key in enumerate(order):
        if not (temps[i] <= temps[i + 1] if key in ("start_max_c", "stop_c") else temps[i] < temps[i + 1]):
            raise ValueError(f"{key}: {temps[i]} C breaks cool_c < warm_c <= start_max_c <= stop_c <= 75 C (the AX-18 shuts itself down at 75 C)")
    for key in ("start_volts", "run_volts"):
        lo, hi = getattr(policy, key)
        if not 0.0 < lo < hi:
            raise ValueError(f"{key}: need [low, high] volts with 0 < low < high, got [{lo}, {hi}]")
    if not 0.0 < policy.stall_fraction <= 1.0:
        raise ValueError(f"stall_fraction: a fraction of the torque limit in (0, 1], got {policy.stall_fraction}")
    _positive("stall_s", policy.stall_s)


@dataclass(frozen=True)
class SessionConfig:
    optimizer: str = "ga"
    pop: int = 24  # a hardware budget: 24 trials of ~20 s is ~8 min a generation
    gens: int = 20
    mutation: float = 0.5
    seed: int = 1
    sigma0: float = 0.25
    periods: int = 12
    warmup_periods: int = 2
    tick_hz: float = 100.0
    gait_period: float = 1.0
    duty: float = 0.6
    move_s: float = 1.5  # smooth move into each gait's start pose
    reevaluate_elite: bool = True  # re-walk the best genome so far once per generation
    reference_every: int = 10  # walk the reference gait every N trials (0 = never), to see drift
    max_attempts: int = 3  # an invalid trial is re-run up to this many times
    seed_from: str = ""  # warm start: a twin session folder whose best genomes seed the first generation

    def check(self) -> None:
        _one_of("optimizer", self.optimizer, ("ga", "cmaes", "random"))
        for name in ("pop", "gens", "periods", "max_attempts"):
            _positive(name, getattr(self, name))
        for name in ("tick_hz", "gait_period", "move_s"):
            _positive(name, getattr(self, name))
        for name in ("warmup_periods", "reference_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.mutation <= 1.0:
            raise ValueError(f"mutation: a probability in (0, 1], got {self.mutation}")


@dataclass(frozen=True)
class Config:
    rig: RigConfig = field(default_factory=RigConfig)
    safety: SafetyPolicy = field(default_factory=SafetyPolicy)
    session: SessionConfig = field(default_factory=SessionConfig)


def _one_of(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}: {value!r} is not one of {', '.join(choices)}")


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name}: must be > 0, got {value}")


def _table(cls: type, data: Any, where: str) -> Any:
    """Build one table's dataclass from TOML data, checking keys and types by the type hints."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a table")
    hints = {k: (tuple if "tuple" in str(v) else v) for k, v in get_type_hints(cls).items()}
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known keys: {', '.join(sorted(names))}")
    values = {}
    for key, value in data.items():
        want = hints[key]
        ok = isinstance(value, want) and not (want is not bool and isinstance(value, bool))
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if want is tuple and isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            value, ok = (float(value[0]), float(value[1])), True
        if not ok:
            kind = "a [low, high] pair of numbers" if want is tuple else want.__name__
            raise ConfigError(f"{where}.{key}: must be {kind}, got {value!r}")
        values[key] = value
    obj = cls(**values)
    try:
        check_safety(obj) if cls is SafetyPolicy else obj.check()
    except ValueError as exc:
        raise ConfigError(f"{where}.{exc}") from None
    return obj


def parse_config(data: dict[str, Any], source: str = "config") -> Config:
    """Validate TOML data (already parsed) into a ``Config``."""
    tables = {"rig": RigConfig, "safety": SafetyPolicy, "session": SessionConfig}
    unknown = sorted(set(data) - set(tables))
    if unknown:
        raise ConfigError(f"{source}: unknown table [{unknown[0]}]; known tables: [rig], [safety], [session]")
    return Config(**{name: _table(cls, data.get(name, {}), f"{source}: [{name}]") for name, cls in tables.items()})


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file; a missing or broken file is a ``ConfigError``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found (see docs/config.md for an example)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_config(data, str(path))
