"""Twin and reality physics files on the command line and in the rig config, and the physics a session stored.

``--twin FILE`` (or ``[twin] file = ...``) is the twin the optimizer, the bo prior
and the predictions use; ``--reality FILE`` is the virtual rig's own physics (a
dry run's robot, or the fast "reality" evaluator). A file is read once, when a
session starts: its physics is stored in the session's settings
(``twin_physics``) or, for a dry run's reality, in the journal's meta
(``REALITY``), so resume never reads the file again. Errors name the flag or
the config key, then the file and its key.

A twin that ``hilgait twin fit`` fitted on one morphology's logs is refused for
another when it fitted the robot's or the rig's constants (masses, contact,
hub: they absorbed that robot's legs); a servo-only twin (the servo laws, the
servo model, reading noise) carries over, and is said to. An ensemble file
(``[[ensemble]]``) is checked the same way, for its own fit and each member's.
Where one twin walks (``play``, ``bench twin``), an ensemble file gives its
own top-level twin (the fit itself, member 1 of a fitted ensemble:
``read_one_twin``), and says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hilgait.sim_twin.physics import PhysicsError, TwinPhysics, load_physics, physics_from_setting, physics_setting
from hilgait.sim_twin.reality import Reality, load_reality, reality_from_setting, reality_setting
from hilgait.trials.session.config import Config
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.settings import SessionSettings

REALITY = "reality_physics"  # journal meta of a dry run: the virtual rig's physics (physics_setting form)
SERVO_SECTIONS = ("stiff", "ax18", "servo_model", "noise")  # fitted constants of the servos: the same servos walk every morphology


def read_physics(path: Path | str, where: str, kind: str = "twin", morphologies: Sequence[str] = ()) -> TwinPhysics:
    """The physics in ``path``; a ``PhysicsError`` starting with ``where`` (``--twin``, ``rig.toml: [twin].file``).

    ``morphologies``: the robots it will walk; a twin fitted on another one is checked (``check_fitted_on``).
    """
    try:
        physics = load_physics(path, kind)
    except PhysicsError as exc:
        raise PhysicsError(f"{where}: {exc.message}", exc.hint) from None
    for m in dict.fromkeys(morphologies):
        for k, twin in enumerate((physics, *physics.ensemble)):
            note = check_fitted_on(twin, m, f"{where} {path}" + (f" (ensemble member {k})" if k else ""))
            if note:
                print(note)
    return physics


def read_one_twin(path: Path | str, where: str, morphologies: Sequence[str] = ()) -> TwinPhysics:
    """The one twin of ``path``: a twin file's, or an ensemble file's own top-level twin (said so: its members are walked by sessions)."""
    physics = read_physics(path, where, morphologies=morphologies)
    if physics.ensemble:
        print(
            f"{where} {path}: an ensemble of {len(physics.ensemble)}; this walks its own twin (the file's top-level constants: "
            "the fit itself, member 1 of a fitted ensemble); evolve, study and the rig's predictions walk every member"
        )
    return physics.centre()


def check_fitted_on(physics: TwinPhysics, morphology: str, where: str) -> str | None:
    """Refuse a twin fitted on another morphology whose fitted keys are not the servos' only; a note when they are (it carries over)."""
    fit = physics.fit or {}
    fitted_on = fit.get("morphology")
    if not fitted_on or fitted_on == morphology:
        return None
    keys = sorted(fit.get("params") or {})
    robot = [k for k in keys if k.partition(".")[0] not in SERVO_SECTIONS]
    if robot:
        raise PhysicsError(
            f"{where} was fitted on the {fitted_on} robot, not the {morphology} one: its fitted {', '.join(robot)} belong to the robot it was fitted on",
            f"fit a twin on the {morphology} robot's logs (hilgait twin fit), or fit the servos' constants only (--params ax18...), which carry over",
        )
    return f"{where}: fitted on the {fitted_on} robot; its fitted {', '.join(keys) or 'nothing'} (the servos' only) carry over to the {morphology} robot"


def read_reality(path: Path | str, where: str = "--reality") -> Reality:
    """The reality in ``path``: a twin physics, or the outside rig's (``engine = "mujoco"``); errors start with ``where``."""
    try:
        return load_reality(path)
    except PhysicsError as exc:
        raise PhysicsError(f"{where}: {exc.message}", exc.hint) from None


def with_twin_file(settings: SessionSettings, path: Path | str | None, where: str = "--twin", morphologies: Sequence[str] | None = None) -> SessionSettings:
    """``settings`` with the physics of ``path`` stored in them (unchanged for None), checked for the robots it will walk (default: the session's)."""
    if path is None or path == "":
        return settings
    robots = (settings.morphology,) if morphologies is None else morphologies
    return settings.with_values(twin_physics=physics_setting(read_physics(path, where, morphologies=robots)))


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
