"""Every ``Robot`` implementation the conformance suite runs over.

A factory takes a ``Morphology`` and returns a ``RobotUnderTest``: the robot,
an odometer for the hub, a way to put the robot at rest in a pose, and a probe
that asks every servo whether its torque is off. Add a hardware-path
implementation here and the whole suite runs on it too.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hilgait.morphology import Morphology
from hilgait.robot.interface import Odometer, Robot
from hilgait.sim_twin.twin import TwinRobot


@dataclass
class RobotUnderTest:
    robot: Robot
    odometer: Odometer
    start: Callable[[np.ndarray], None]  # put the robot at rest in pose q0 (rad), torque off
    torque_off: Callable[[], bool]  # True if every servo reports torque disabled
    close: Callable[[], None]


def twin(morph: Morphology) -> RobotUnderTest:
    robot = TwinRobot(morph)
    return RobotUnderTest(
        robot=robot,
        odometer=robot.odometer,
        start=robot.reset,
        torque_off=lambda: not robot.torque_enabled,
        close=robot.close,
    )


def dynamixel_sim(morph: Morphology) -> RobotUnderTest:
    """DynamixelRobot through the real dynamixel-sdk to the byte-exact virtual AX-18 bus in process (``SimRig``: a loopback
    port, simulated time): the driver's whole path but the OS serial port, at any host load."""
    from hilgait.robot.dynamixel import DynamixelRobot
    from hilgait.sim_twin.inprocess_rig import SimRig

    rig = SimRig(morph.name)
    return RobotUnderTest(
        robot=DynamixelRobot(rig.port, morph, read_speed_load=True, clock=rig.clock),
        odometer=rig.odometer(),
        start=rig.reset,
        torque_off=lambda: not any(rig.truth().torque),
        close=rig.close,
    )


def dynamixel_virtual(morph: Morphology) -> RobotUnderTest:
    """DynamixelRobot through the real dynamixel-sdk to the virtual rig process on a pty (real time): the OS serial path
    (pyserial, termios, a reply crossing processes), which the in-process ``dynamixel_sim`` does not exercise."""
    from hilgait.robot.dynamixel import DynamixelRobot
    from hilgait.robot.readplan import BusTooSlow, ReadPlan
    from hilgait.sim_twin.pty_rig import start_rig

    class PatientDynamixel(DynamixelRobot):
        """The real driver; a bus that a busy host made measure too slow for the tick is waited for and measured again
        (a few times) before the refusal stands: the conformance suite is not about that refusal."""

        def measure(self) -> ReadPlan:
            for k in range(4):
                try:
                    return super().measure()
                except BusTooSlow:
                    if k == 3:
                        raise
                    time.sleep(10.0)
            raise AssertionError("unreachable")

    rig = start_rig(morph.name)
    return RobotUnderTest(
        robot=PatientDynamixel(rig.port, morph, read_speed_load=True, margin_ms=20.0),  # a loaded CI host can stall the rig process for ms
        odometer=rig.odometer(),
        start=rig.reset,
        torque_off=lambda: not any(rig.truth().torque),
        close=rig.close,
    )


FACTORIES: dict[str, Callable[[Morphology], RobotUnderTest]] = {"twin": twin, "dynamixel-sim": dynamixel_sim, "dynamixel-virtual": dynamixel_virtual}
#: The factories that promise bit-identical results for identical commands (simulators only).
DETERMINISTIC: tuple[str, ...] = ("twin",)
#: The factories that run in real time (their tests are marked ``realtime``: ``make test-fast`` skips them).
REAL_TIME: tuple[str, ...] = ("dynamixel-virtual",)
