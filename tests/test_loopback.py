"""The in-process loopback port: the real dynamixel-sdk and the real driver on a ``VirtualBus``, on simulated time."""

from __future__ import annotations

import pytest
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler

from hilgait.clock import SimClock
from hilgait.morphology import morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.errors import BusError
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.loopback import LoopbackPort
from hilgait.sim_twin.virtual_bus import VirtualBus

IDS = (1, 2, 3, 4, 5, 6)


def _port(faults: Faults = Faults()) -> tuple[LoopbackPort, VirtualBus, SimClock]:
    clock = SimClock()
    bus = VirtualBus(IDS, faults, wire_time=True)
    port = LoopbackPort(bus, clock)
    assert port.openPort()
    return port, bus, clock


def test_a_read_costs_its_modeled_wire_time_on_the_simulated_clock() -> None:
    port, bus, clock = _port(Faults(usb_latency_ms=1.0))
    value, result, error = PacketHandler(1.0).read2ByteTxRx(port, 3, 0)  # model number
    assert (value, result, error) == (18, COMM_SUCCESS, 0)
    # 8 B out, 8 B back at 1 Mbps (10 us a byte), the factory return delay (250 x 2 us), and 1 ms of USB time.
    assert clock.now() == pytest.approx(16 * 10e-6 + 500e-6 + 1e-3, abs=1e-9)


def test_a_servo_that_does_not_answer_times_out_after_the_packet_timeout_on_the_clock() -> None:
    port, _, clock = _port()
    _, result, _ = PacketHandler(1.0).read1ByteTxRx(port, 9, 3)
    assert result == COMM_RX_TIMEOUT
    expected = (port.tx_time_per_byte * (7 + 8) + 0.508 + 2.0 * port.latency_ms + port.margin_ms) * 1e-3  # AxPort.setPacketTimeout
    assert clock.now() == pytest.approx(expected, abs=1e-9)


def test_fed_garbage_and_a_tampered_reply_reach_the_sdk_as_corrupt_replies() -> None:
    port, _, clock = _port()
    packet = PacketHandler(1.0)
    port.tamper = lambda request, replies, now: [(due, raw[:-1] + bytes([raw[-1] ^ 0xFF])) for due, raw in replies]  # bad checksum
    assert packet.read1ByteTxRx(port, 1, 3)[1] == COMM_RX_CORRUPT
    port.tamper = lambda request, replies, now: [(due, raw[:5]) for due, raw in replies]  # cut short
    assert packet.read1ByteTxRx(port, 1, 3)[1] == COMM_RX_CORRUPT
    port.tamper = None
    port.feed(b"\xff\xff\x01\x09", at=clock.now() + 1.0)  # arrives later, in the middle of nothing
    assert packet.read1ByteTxRx(port, 1, 3)[:2] == (1, COMM_SUCCESS)
    assert port.getBytesAvailable() == 0
    clock.sleep_until(clock.now() + 2.0)
    assert port.getBytesAvailable() == 4


def test_the_driver_runs_on_the_loopback_and_turns_torque_off() -> None:
    port, bus, clock = _port(Faults(usb_latency_ms=1.0))
    port.closePort()
    robot = DynamixelRobot(port, morphology("active"), clock=clock, latency_ms=1.0)
    with robot:
        assert bus.torque().all()
        t0 = clock.now()
        state = robot.read()
        robot.write(state.position)
        assert clock.now() > t0  # the reads took simulated time
    assert not bus.torque().any()


def test_torque_off_on_a_bus_gone_silent_retries_until_its_timeout_in_simulated_time() -> None:
    port, bus, clock = _port()
    port.closePort()
    robot = DynamixelRobot(port, morphology("active"), clock=clock, latency_ms=1.0, torque_off_timeout_s=0.5)
    robot.torque_on()
    t0 = clock.now()
    bus.silence.start, bus.silence.until = t0, t0 + 1e9
    with pytest.raises(BusError, match="could not confirm torque off"):
        robot.torque_off()
    assert 0.5 < clock.now() - t0 < 0.6  # the retries waited on the simulated clock (to the deadline, then one more pass)
