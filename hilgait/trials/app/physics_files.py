"""Twin and reality physics files on the command line and in the rig config, and the physics a session stored.

``--twin FILE`` (or ``[twin] file = ...``) is the twin the optimizer, the bo prior
and the predictions use; ``--reality FILE`` is the virtual rig's own physics (a
dry run's robot, or the fast "reality" evaluator). A file is read once, when a
session starts: its physics is stored in the session's settings
(``twin_physics``) or, for a dry run's reality, in the journal's meta
(``REALITY``), so resume never reads the file again. Errors name the flag or
the config key, then the file and its key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hilgait.sim_twin.physics import PhysicsError, TwinPhysics, load_physics, physics_from_setting, physics_setting
from hilgait.sim_twin.reality import Reality, load_reality, reality_from_setting, reality_setting
from hilgait.trials.session.config import Config
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.settings import SessionSettings

REALITY = "reality_physics"  # journal meta of a dry run: the virtual rig's physics (physics_setting form)


def read_physics(path: Path | str, where: str, kind: str = "twin") -> TwinPhysics:
    """The physics in ``path``; a ``PhysicsError`` starting with ``where`` (``--twin``, ``rig.toml: [twin].file``)."""
    try:
        return load_physics(path, kind)
    except PhysicsError as exc:
        raise PhysicsError(f"{where}: {exc.message}", exc.hint) from None


def read_reality(path: Path | str, where: str = "--reality") -> Reality:
    """The reality in ``path``: a twin physics, or the outside rig's (``engine = "mujoco"``); errors start with ``where``."""
    try:
        return load_reality(path)
    except PhysicsError as exc:
        raise PhysicsError(f"{where}: {exc.message}", exc.hint) from None


def with_twin_file(settings: SessionSettings, path: Path | str | None, where: str = "--twin") -> SessionSettings:
    """``settings`` with the physics of ``path`` stored in them (unchanged for None)."""
    if path is None or path == "":
        return settings
    return settings.with_values(twin_physics=physics_setting(read_physics(path, where)))


def with_config_twin(cfg: Config, source: str, twin: Path | None = None) -> Config:
    """The config with its session's twin physics read from ``--twin`` (given: it wins) or ``[twin].file``."""
    if twin is not None:
        session = with_twin_file(cfg.session, twin, "--twin")
    else:
        session = with_twin_file(cfg.session, cfg.twin.file or None, f"{source}: [twin].file")
    return Config(cfg.rig, cfg.safety, session, cfg.twin)


def session_physics(settings: SessionSettings, source: str = "the session") -> TwinPhysics:
    """The twin physics a session stored (the default twin for {})."""
    return physics_from_setting(settings.twin_physics, f"{source}: twin_physics")


def reality_meta(physics: Reality | None) -> dict[str, Any]:
    """The journal meta a dry run stores for its virtual rig's physics (none for the default)."""
    return {} if physics is None or physics == TwinPhysics() else {REALITY: reality_setting(physics)}


def stored_reality(journal: Journal) -> Reality | None:
    stored = journal.meta(REALITY)
    return None if stored is None else reality_from_setting(stored, f"{journal.folder}: {REALITY}")
