"""Torque enable reads 0 on every servo after every way a run can end.

Normal exit, exception and bus loss run in this process on ``SimRig`` (the
byte-exact bus behind a loopback port, simulated time). Ctrl-C (SIGINT) and
SIGTERM hit a driver running a gait in a subprocess, as they would on the rig:
those are real time, on the rig process's pty, since the rig must outlive the
signalled process to be asked what its servos were left with.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from dynamixel_sdk import PacketHandler, PortHandler

from hilgait.morphology import morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.errors import BusError
from hilgait.robot.servo_bus import AxPort
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.pty_rig import start_rig

STATIC = morphology("static")

WORKER = """
import sys
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.interface import HubReading
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig

class NoHub:
    def read(self):
        return HubReading(0.0, 0.0, 0.0, 0.0)

m = morphology("static")
with DynamixelRobot(sys.argv[1], m) as robot:
    print("walking", flush=True)
    run_trial(robot, NoHub(), default_genome(m), TrialConfig(periods=30))
"""


@pytest.fixture
def rig():
    """The in-process rig, on simulated time."""
    with SimRig("static") as handle:
        yield handle


@pytest.fixture(scope="module")
def pty_rig():
    """The rig process on a pty, in real time."""
    with start_rig("static") as handle:
        yield handle


def torque_registers(port: str | AxPort) -> list[int]:
    """What each servo's torque-enable register says, asked with a raw SDK session."""
    port, ph = (PortHandler(port) if isinstance(port, str) else port), PacketHandler(1.0)
    assert port.openPort()
    try:
        return [ph.read1ByteTxRx(port, i, 24)[0] for i in range(1, 7)]
    finally:
        port.closePort()


def assert_all_off(rig) -> None:
    assert not any(rig.truth().torque)
    assert torque_registers(rig.port) == [0] * 6


def test_normal_exit(rig) -> None:
    with DynamixelRobot(rig.port, STATIC, clock=rig.clock) as robot:
        robot.write(robot.read().position)
        assert all(rig.truth().torque)
    assert_all_off(rig)


def test_exception(rig) -> None:
    with pytest.raises(ZeroDivisionError):
        with DynamixelRobot(rig.port, STATIC, clock=rig.clock) as robot:
            robot.read()
            1 / 0
    assert_all_off(rig)


def test_a_torque_on_while_on_restores_the_callers_signal_handlers_at_exit(rig) -> None:
    """A session turns torque on again before a trial (a lost one may have left the legs limp): at the exit the caller's
    SIGTERM and SIGINT handlers are back, not the driver's (its SIGTERM handler had leaked into the test process)."""
    term, interrupt = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with DynamixelRobot(rig.port, STATIC, clock=rig.clock) as robot:
        assert signal.getsignal(signal.SIGTERM) is not term  # the driver's: torque off, then exit
        robot.torque_on()
    assert signal.getsignal(signal.SIGTERM) is term and signal.getsignal(signal.SIGINT) is interrupt
    assert_all_off(rig)


def test_bus_loss(rig) -> None:
    with pytest.raises(BusError):
        with DynamixelRobot(rig.port, STATIC, clock=rig.clock) as robot:
            rig.inject(silent=0.5)  # unplugged: nothing heard, nothing answered
            for _ in range(200):
                robot.write(np.zeros(6))
                robot.read()
    assert_all_off(rig)  # the torque-off retries landed once the bus was back


@pytest.mark.realtime  # a subprocess driving the rig process's pty, in real time (see the module docstring)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal(pty_rig, sig) -> None:
    rig = pty_rig
    rig.reset()
    proc = subprocess.Popen([sys.executable, "-c", WORKER, rig.port], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "walking", proc.stderr.read()
        time.sleep(0.5)
        assert all(rig.truth().torque)
        proc.send_signal(sig)
        code = proc.wait(10)
    finally:
        proc.kill()
        proc.wait()
    assert code != 0
    assert_all_off(rig)
