"""The two hardware boundaries every trial uses, ``Robot`` and ``Odometer``, and two capabilities.

Implementations: the PyBullet twin (``hilgait.sim_twin.twin.TwinRobot``) and the
Dynamixel driver (``hilgait.robot``). The trial runner never knows which one it
drives. All quantities are SI: rad, rad/s, N m, m, s.

Capabilities a session uses where a robot has them, as small Protocols:
``Torque`` (switch torque on and off between trials, not only on ``with``'s
exit) and ``Telemetered`` (servo temperatures, voltages and loads).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, runtime_checkable

import numpy as np

from hilgait.clock import Clock
from hilgait.morphology import Morphology
from hilgait.robot.safety import Telemetry


@dataclass(frozen=True, slots=True)
class JointState:
    """One reading of every joint, in the robot's joint order."""

    t: float  # s, on the robot's clock
    position: np.ndarray  # rad
    velocity: np.ndarray  # rad/s
    effort: np.ndarray  # N m (servo load); NaN where the robot does not measure it
    # s, per joint, when each position was read where the robot reads them one by one (None: all at ``t``);
    # a joint not read in this reading has NaN position (never its previous value repeated)
    read_t: np.ndarray | None = None


@runtime_checkable
class Robot(Protocol):
    """Read joint state, write joint targets; a context manager whose exit turns torque off.

    ``write`` clamps every target to the joint limits before it reaches a servo:
    no caller can command a joint past its limits.
    """

    @property
    def morphology(self) -> Morphology: ...

    @property
    def clock(self) -> Clock: ...

    def __enter__(self) -> Robot: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...

    def read(self) -> JointState: ...

    def write(self, targets: np.ndarray) -> None: ...


@runtime_checkable
class Torque(Protocol):
    """Torque on and off between trials: ``with robot:`` is one ``torque_on`` ... ``torque_off``."""

    def torque_on(self) -> None:
        """Verify the robot, hold every joint where it is, torque on; cleans up after itself if it raises."""
        ...

    def torque_off(self) -> None:
        """Every joint limp; raises ``BusError`` when that cannot be confirmed (cut the power)."""
        ...


@runtime_checkable
class Telemetered(Protocol):
    """Servo temperature, voltage and load: read now (between trials), or the latest (no bus traffic, during one)."""

    def telemetry(self) -> Telemetry: ...

    def latest_telemetry(self) -> Telemetry: ...


@dataclass(frozen=True, slots=True)
class HubReading:
    """Where the robot is on its circle, measured at time ``t``."""

    t: float  # s
    angle: float  # rad, unwrapped hub angle (positive = walking forward)
    arc: float  # m, path radius x angle
    sigma: float  # m, 1-sigma uncertainty of ``arc`` (0 for ground truth)
    pitch: float = 0.0  # rad, body (beam) pitch; 0 where the rig does not measure it


@runtime_checkable
class Odometer(Protocol):
    """Timestamped hub position: encoder, camera, fused, or the twin's ground truth."""

    def read(self) -> HubReading: ...
