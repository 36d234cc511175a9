"""The rig and session config file (TOML), validated with errors that name the field.

Four tables, every key optional (defaults are what a first session on the
rig wants); unknown keys are errors, so a typo never silently falls back to a
default::

    [rig]       # where the robot is and how to talk to it (and which robot and morphology)
    [safety]    # thermal, voltage and load limits: the driver's ``SafetyPolicy``
    [session]   # optimizer, budget and trial settings: ``SessionSettings``
    [twin]      # file = "twin.toml": the twin's physics (``hilgait twin fit`` writes it); empty = the default twin

``[rig]``'s ``robot`` and ``morphology`` keys are the session's settings of
those names (one schema: ``SessionSettings``); the file keeps them in
``[rig]`` because that is where a user looks for them. Loading writes
nothing: a broken file raises ``ConfigError`` before any session folder exists.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, get_type_hints

from hilgait.errors import UserError, did_you_mean
from hilgait.robot import ax18
from hilgait.robot.safety import SafetyPolicy
from hilgait.trials.session.settings import SessionSettings, on_robot_defaults

RIG_SETTINGS = ("robot", "morphology")  # session settings written in the [rig] table
NOT_IN_FILES = ("seed_genomes", "twin_physics")  # session settings a config file cannot set (from seed_from, from [twin].file)


class ConfigError(UserError):
    """A config file that cannot be used; the message names the file, table and key."""


@dataclass(frozen=True)
class RigConfig:
    """Where the robot is and how to talk to it."""

    port: str = ""  # serial port of the servo bus, e.g. /dev/ttyUSB0
    baud: int = 1_000_000
    reply_margin_ms: float = 2.0  # extra wait for a servo's reply beyond wire time + latency timer (slow hosts, hubs)
    joint_map: str = ""  # JSON joint map; empty = the default map for the morphology
    calibration: str = ""  # calibration file; empty = uncalibrated defaults (0.55 m path radius)
    encoder_port: str = ""  # hub encoder's serial port; empty = no encoder
    camera: str = ""  # camera device index or video file; empty = no camera

    def check(self) -> None:
        if self.baud not in ax18.BAUD_REGISTER:
            raise UserError(f"baud: {self.baud} is not an AX-18 rate; choose one of {', '.join(str(b) for b in sorted(ax18.BAUD_REGISTER, reverse=True))}")
        _positive("reply_margin_ms", self.reply_margin_ms)


@dataclass(frozen=True)
class TwinConfig:
    """Which twin the session's predictions, prior and twin trials use: a physics file (read when the session starts;
    the session stores the physics itself, so resume never reads it again)."""

    file: str = ""  # twin physics TOML (docs/twin.md); empty = the default twin


def check_safety(policy: SafetyPolicy) -> None:
    """The ``[safety]`` table is the driver's ``SafetyPolicy``; check its numbers hang together."""
    order = ("cool_c", "warm_c", "start_max_c", "stop_c")
    temps = [getattr(policy, k) for k in order] + [75.0]
    for i, key in enumerate(order):
        if not (temps[i] <= temps[i + 1] if key in ("start_max_c", "stop_c") else temps[i] < temps[i + 1]):
            raise UserError(f"{key}: {temps[i]} C breaks cool_c < warm_c <= start_max_c <= stop_c <= 75 C (the AX-18 shuts itself down at 75 C)")
    for key in ("start_volts", "run_volts"):
        lo, hi = getattr(policy, key)
        if not 0.0 < lo < hi:
            raise UserError(f"{key}: need [low, high] volts with 0 < low < high, got [{lo}, {hi}]")
    if not 0.0 < policy.stall_fraction <= 1.0:
        raise UserError(f"stall_fraction: a fraction of the torque limit in (0, 1], got {policy.stall_fraction}")
    for key in ("stall_s", "stall_error_rad", "stall_move_rad", "stall_gap_s"):
        _positive(key, getattr(policy, key))


@dataclass(frozen=True)
class Config:
    """An on-robot session's setup: the rig, its safety policy and the session's settings."""

    rig: RigConfig = field(default_factory=RigConfig)
    safety: SafetyPolicy = field(default_factory=SafetyPolicy)
    session: SessionSettings = field(default_factory=on_robot_defaults)
    twin: TwinConfig = field(default_factory=TwinConfig)

    def to_dict(self) -> dict[str, Any]:
        """The TOML-shaped dict ``parse_config`` reads back (``[rig]`` holding robot and morphology)."""
        session = self.session.to_dict()
        rig = {**asdict(self.rig), **{k: session.pop(k) for k in RIG_SETTINGS}}
        for k in NOT_IN_FILES:
            session.pop(k)
        safety = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.safety).items()}
        return {"rig": rig, "safety": safety, "session": session, "twin": asdict(self.twin)}

    def rig_dict(self) -> dict[str, Any]:
        """What the journal stores beside the settings: ``[rig]``, ``[safety]`` and ``[twin]`` (the settings, with the
        twin's physics itself, are stored once, apart)."""
        d = self.to_dict()
        return {"rig": {k: v for k, v in d["rig"].items() if k not in RIG_SETTINGS}, "safety": d["safety"], "twin": d["twin"]}


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise UserError(f"{name}: must be > 0, got {value}")


def _table(cls: type, data: Any, where: str, names: set[str] | None = None) -> dict[str, Any]:
    """One table's values from TOML data, checking keys (``names``, default the dataclass's) and types by the type hints."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a table")
    hints = {k: (tuple if "tuple" in str(v) else v) for k, v in get_type_hints(cls).items()}
    names = names if names is not None else {f.name for f in fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        guess = did_you_mean(unknown[0], names)
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}{guess}; known keys: {', '.join(sorted(names))}")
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
    return values


def _build(make: Any, values: dict[str, Any], where: str) -> Any:
    try:
        return make(**values)
    except UserError as exc:  # each check names its key first
        raise ConfigError(f"{where}.{exc}") from None


def _checked_safety(**values: Any) -> SafetyPolicy:
    policy = SafetyPolicy(**values)
    check_safety(policy)
    return policy


def _checked_rig(**values: Any) -> RigConfig:
    rig = RigConfig(**values)
    rig.check()
    return rig


def parse_config(data: dict[str, Any], source: str = "config", base: SessionSettings | None = None) -> Config:
    """Validate TOML data (already parsed) into a ``Config``; settings not given come from ``base`` (default: the rig's)."""
    tables = ("rig", "safety", "session", "twin")
    unknown = sorted(set(data) - set(tables))
    if unknown:
        raise ConfigError(f"{source}: unknown table [{unknown[0]}]; known tables: [rig], [safety], [session], [twin]")
    settings = {f.name for f in fields(SessionSettings)}
    rig_keys = {f.name for f in fields(RigConfig)} | set(RIG_SETTINGS)
    rig_values = _table(_RigFile, data.get("rig", {}), f"{source}: [rig]", rig_keys)
    session_values = _table(SessionSettings, data.get("session", {}), f"{source}: [session]", settings - set(RIG_SETTINGS) - set(NOT_IN_FILES))
    base = base if base is not None else on_robot_defaults()
    for key in RIG_SETTINGS:  # checked here, so an error names the table the key is in
        if key in rig_values:
            session_values[key] = rig_values.pop(key)
            _build(base.with_values, {key: session_values[key]}, f"{source}: [rig]")
    return Config(
        rig=_build(_checked_rig, rig_values, f"{source}: [rig]"),
        safety=_build(_checked_safety, _table(SafetyPolicy, data.get("safety", {}), f"{source}: [safety]"), f"{source}: [safety]"),
        session=_build(base.with_values, session_values, f"{source}: [session]"),
        twin=_build(TwinConfig, _table(TwinConfig, data.get("twin", {}), f"{source}: [twin]"), f"{source}: [twin]"),
    )


@dataclass(frozen=True)
class _RigFile(RigConfig):
    """The ``[rig]`` table's keys and types: ``RigConfig`` plus the two session settings it holds."""

    robot: str = ""
    morphology: str = ""


def load_config(path: str | Path, base: SessionSettings | None = None) -> Config:
    """Read and validate a TOML config file (settings not in it from ``base``); a missing or broken file is a ``ConfigError``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found (see docs/config.md for an example)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_config(data, str(path), base)


def merged_config(path: str | Path | None, base: SessionSettings | None, given: dict[str, Any], port: str | None) -> Config:
    """The one merge of a new session's settings: the flags ``given`` (and ``port``) over the config file at ``path``
    (none: no file) over ``base`` (default: the rig's); a flag not given never overwrites the file. The file is
    checked as the file, the flags over it as the command line, so each error names where its value came from."""
    cfg = load_config(path, base) if path else Config(session=base if base is not None else on_robot_defaults())
    d = cfg.to_dict()
    for key in RIG_SETTINGS:
        if given.get(key) is not None:
            d["rig"][key] = given[key]
    d["session"].update({k: v for k, v in given.items() if v is not None and k not in RIG_SETTINGS})
    if port is not None:
        d["rig"]["port"] = port
    return parse_config(d, "command line", base=cfg.session)
