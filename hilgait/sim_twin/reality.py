"""A reality: the physics a virtual rig walks on, either the twin's own equations with other constants (``TwinPhysics``)
or the outside rig on MuJoCo (``OutsidePhysics``, a reality file with ``engine = "mujoco"``).

``build_robot`` makes the simulated robot for either; ``TwinRig`` (behind the
virtual bus) and the fast reality evaluator take any ``SimulatedRobot``.
``load_reality`` reads a reality file of either kind; ``reality_setting`` /
``reality_from_setting`` are what a journal stores.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from hilgait.clock import Clock
from hilgait.morphology import Morphology
from hilgait.robot.interface import JointState, Odometer
from hilgait.sim_twin.outside.robot import OutsideRobot
from hilgait.sim_twin.outside.spec import OutsidePhysics, describe_outside, is_outside_document, is_varying_outside, outside_setting, parse_outside
from hilgait.sim_twin.physics import PhysicsError, TwinPhysics, describe_physics, is_varying, parse_physics, physics_setting
from hilgait.sim_twin.twin import TwinRobot

Reality = TwinPhysics | OutsidePhysics


class SimulatedRobot(Protocol):
    """What a virtual rig drives: a ``Robot`` on simulated time that ``TwinRig`` can step and command like a bus's servos."""

    @property
    def morphology(self) -> Morphology: ...

    @property
    def clock(self) -> Clock: ...

    @property
    def odometer(self) -> Odometer: ...

    @property
    def sim_time(self) -> float: ...

    @property
    def trial(self) -> int: ...

    def reset(self, q0: np.ndarray | None = None, trial: int | None = None) -> None: ...

    def new_trial(self, trial: int | None = None) -> None: ...

    def step_until(self, t: float) -> None: ...

    def hub_angles(self) -> tuple[float, float]: ...

    def read(self) -> JointState: ...

    def joint_state(self) -> JointState: ...

    def write(self, targets: np.ndarray) -> None: ...

    def command(
        self, goal: np.ndarray, enabled: bool | np.ndarray | None = None, torque_limit: float | np.ndarray | None = None,
        speed_limit: float | np.ndarray | None = None,
    ) -> None: ...

    def torque_on(self) -> None: ...

    def torque_off(self) -> None: ...

    def __enter__(self) -> SimulatedRobot: ...

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None: ...

    def close(self) -> None: ...


def build_robot(morph: Morphology, reality: Reality, gui: bool = False, lifted: bool = False) -> SimulatedRobot:
    """The simulated robot of ``reality``: the PyBullet twin for a ``TwinPhysics``, the MuJoCo rig for an ``OutsidePhysics``;
    ``lifted``: in the bench's world (lifted off the floor, the hub locked: ``twin record --bench``)."""
    if isinstance(reality, OutsidePhysics):
        if gui:
            raise PhysicsError("the outside rig (MuJoCo) has no window here", "leave --gui out")
        return OutsideRobot(morph, reality, lifted=lifted)
    return TwinRobot(morph, reality, gui=gui, lifted=lifted)


def parse_reality(data: dict[str, Any], source: str) -> Reality:
    """A parsed reality document: the outside rig's when it names an ``engine``, else a twin physics."""
    return parse_outside(data, source) if is_outside_document(data) else parse_physics(data, source)


def load_reality(path: str | Path) -> Reality:
    """Read and validate a reality file of either kind; a missing or broken file is a ``PhysicsError`` naming it."""
    path = Path(path)
    hint = "give a reality file such as examples/reality/soft.toml or examples/reality/outside.toml, or leave --reality out for the default twin's physics"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PhysicsError(f"reality file {path}: cannot read it ({exc.strerror})", hint) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PhysicsError(f"reality file {path}: not valid TOML: {exc}") from None
    return parse_reality(data, str(path))


def reality_setting(reality: Reality) -> dict[str, Any]:
    """The reality as a journal stores it (JSON); {} for the default twin."""
    return outside_setting(reality) if isinstance(reality, OutsidePhysics) else physics_setting(reality)


def reality_from_setting(stored: dict[str, Any], source: str) -> Reality:
    return TwinPhysics() if not stored else parse_reality(stored, source)


def is_varying_reality(reality: Reality) -> bool:
    """True for a reality whose trials differ (per-trial variation or reading noise)."""
    return is_varying_outside(reality) if isinstance(reality, OutsidePhysics) else is_varying(reality)


def describe_reality(reality: Reality) -> str:
    return describe_outside(reality) if isinstance(reality, OutsidePhysics) else describe_physics(reality)
