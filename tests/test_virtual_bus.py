"""The virtual AX-18 bus answers a raw dynamixel-sdk script (not hilgait's driver) like six AX-18As."""

from __future__ import annotations

import time

import numpy as np
import pytest
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncWrite, PacketHandler, PortHandler

from hilgait.robot.errors import ErrorBits
from hilgait.robot.protocol1 import encode
from hilgait.sim_twin.faults import Faults, FaultsError, parse_faults
from hilgait.sim_twin.pty_rig import start_rig
from hilgait.sim_twin.virtual_bus import VirtualBus, thermal_step


@pytest.fixture(scope="module")
def rig():
    with start_rig("active") as handle:
        yield handle


@pytest.fixture
def sdk(rig):
    rig.reset()
    rig.inject(drop=0.0, corrupt=0.0)
    port = PortHandler(rig.port)
    assert port.openPort()
    yield port, PacketHandler(1.0)
    port.closePort()


@pytest.mark.realtime
def test_ping_finds_six_ax18s_and_nothing_else(sdk) -> None:
    port, ph = sdk
    for i in range(1, 7):
        assert ph.ping(port, i) == (18, COMM_SUCCESS, 0)
    assert ph.ping(port, 7)[1] == COMM_RX_TIMEOUT


@pytest.mark.realtime
def test_eeprom_defaults_and_write_read_back(sdk) -> None:
    port, ph = sdk
    assert ph.read1ByteTxRx(port, 3, 5) == (250, COMM_SUCCESS, 0)  # return delay 500 us
    assert ph.read2ByteTxRx(port, 3, 8) == (1023, COMM_SUCCESS, 0)  # CCW limit
    assert ph.read1ByteTxRx(port, 3, 18) == (0x24, COMM_SUCCESS, 0)  # shutdown: overheat + overload
    assert ph.write1ByteTxRx(port, 3, 5, 0) == (COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 3, 6, 200) == (COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 3, 5)[0] == 0 and ph.read2ByteTxRx(port, 3, 6)[0] == 200


@pytest.mark.realtime
def test_error_bits_angle_limit_range_instruction_checksum(sdk) -> None:
    port, ph = sdk
    ph.write2ByteTxRx(port, 2, 6, 400)
    ph.write2ByteTxRx(port, 2, 8, 600)
    assert ph.write2ByteTxRx(port, 2, 30, 900) == (COMM_SUCCESS, ErrorBits.ANGLE_LIMIT)
    assert ph.read2ByteTxRx(port, 2, 30)[0] == 600  # clamped to the CCW limit
    assert ph.write2ByteTxRx(port, 2, 36, 5) == (COMM_SUCCESS, ErrorBits.RANGE)  # present position is read-only
    assert ph.write1ByteTxRx(port, 2, 24, 2) == (COMM_SUCCESS, ErrorBits.RANGE)
    assert ph.action(port, 2) == COMM_SUCCESS
    # ACTION without REG_WRITE: instruction error (the SDK's action() drops the error byte: read the raw reply)
    port.writePort(encode(2, 0x05))
    port.setPacketTimeout(6)
    raw, result = ph.rxPacket(port)
    assert result == COMM_SUCCESS and raw[4] == ErrorBits.INSTRUCTION
    bad = bytearray(encode(2, 0x02, bytes([36, 2])))
    bad[-1] ^= 0xFF
    port.writePort(bytes(bad))
    port.setPacketTimeout(8)
    raw, result = ph.rxPacket(port)
    assert result == COMM_SUCCESS and raw[4] == ErrorBits.CHECKSUM
    port.writePort(encode(2, 0x42))  # no such instruction
    port.setPacketTimeout(6)
    raw, result = ph.rxPacket(port)
    assert raw[4] == ErrorBits.INSTRUCTION


@pytest.mark.realtime
def test_reg_write_waits_for_action_and_status_return_level(sdk) -> None:
    port, ph = sdk
    assert ph.regWriteTxRx(port, 4, 30, 2, [0x58, 0x02]) == (COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 4, 44)[0] == 1  # registered
    assert ph.read2ByteTxRx(port, 4, 30)[0] != 600
    port.writePort(encode(4, 0x05))
    port.setPacketTimeout(6)
    assert ph.rxPacket(port)[0][4] == 0
    assert ph.read2ByteTxRx(port, 4, 30)[0] == 600
    assert ph.write1ByteTxRx(port, 4, 16, 1) == (COMM_SUCCESS, 0)  # status only for READ from now on
    assert ph.write1ByteTxRx(port, 4, 25, 1)[0] == COMM_RX_TIMEOUT
    assert ph.read1ByteTxRx(port, 4, 25) == (1, COMM_SUCCESS, 0)


@pytest.mark.realtime
def test_sync_write_moves_the_twins_joints_and_reads_return_physics(sdk, rig) -> None:
    port, ph = sdk
    start = np.array(rig.truth().q)
    goals = [int(t) + (40 if k % 2 else -40) for k, t in enumerate(rig.truth().goal_ticks)]
    for i in range(1, 7):
        ph.write1ByteTxRx(port, i, 24, 1)
    sync = GroupSyncWrite(port, ph, 30, 2)
    for i, g in zip(range(1, 7), goals):
        sync.addParam(i, [g & 0xFF, g >> 8])
    assert sync.txPacket() == COMM_SUCCESS
    time.sleep(0.6)
    truth = rig.truth()
    moved = np.array(truth.q) - start
    assert np.abs(moved).min() > 0.05  # 40 ticks = 0.2 rad asked; every joint moved toward its goal
    asked = np.where(np.arange(6) % 2, 1.0, -1.0)
    assert (np.sign(moved) == asked).sum() >= 5  # toward its goal (a loaded hip may be pushed by the body)
    present = np.array([ph.read2ByteTxRx(port, i, 36)[0] for i in range(1, 7)])
    expected = np.round(np.array(rig.truth().q) / (np.radians(300) / 1024)) + 512
    assert np.abs(present - expected).max() <= 3  # present position is the twin's joint angle, in ticks
    load = [ph.read2ByteTxRx(port, i, 40) for i in range(1, 7)]
    assert all(r[1] == COMM_SUCCESS for r in load) and any(r[0] & 0x3FF for r in load)  # holding the body up takes torque


@pytest.mark.realtime
def test_overheating_sets_the_bit_and_shuts_the_servo_down(sdk, rig) -> None:
    port, ph = sdk
    ph.write1ByteTxRx(port, 5, 24, 1)
    rig.inject(heat=(4, 80.0))  # servo index 4 = ID 5
    temp, result, error = ph.read1ByteTxRx(port, 5, 43)
    assert result == COMM_SUCCESS and temp >= 79 and error & ErrorBits.OVERHEATING
    assert ph.read1ByteTxRx(port, 5, 24)[0] == 0 and not rig.truth().torque[4]
    rig.inject(heat=(4, 30.0))


@pytest.mark.realtime
def test_dropped_corrupt_and_silent_replies(sdk, rig) -> None:
    port, ph = sdk
    rig.inject(drop=1.0)
    assert ph.read2ByteTxRx(port, 1, 36)[1] == COMM_RX_TIMEOUT
    rig.inject(drop=0.0, corrupt=1.0)
    assert ph.read2ByteTxRx(port, 1, 36)[1] == COMM_RX_CORRUPT
    rig.inject(corrupt=0.0, silent=0.3)
    assert ph.read2ByteTxRx(port, 1, 36)[1] == COMM_RX_TIMEOUT
    time.sleep(0.35)
    assert ph.read2ByteTxRx(port, 1, 36)[1] == COMM_SUCCESS
    assert rig.truth().stats["dropped"] >= 1 and rig.truth().stats["corrupted"] >= 1


def test_wire_time_is_emulated_at_the_configured_baud() -> None:
    bus = VirtualBus((1, 2), wire_time=True)
    read = encode(1, 0x02, bytes([36, 2]))  # 8 bytes out, 8 back, return delay 250 (500 us)
    (due, reply), = bus.receive(read, now=10.0)
    assert due == pytest.approx(10.0 + 8e-5 + 5e-4 + 8e-5)
    assert len(reply) == 8
    bus.servos[1].set("return_delay_time", 0)
    (due2, _), = bus.receive(encode(2, 0x02, bytes([36, 2])), now=10.0)  # queued behind the first on the wire
    assert due2 == pytest.approx(due + 16e-5)


def test_usb_latency_delays_every_reply_not_the_wire() -> None:
    bus = VirtualBus((1, 2), Faults(usb_latency_ms=2.0), wire_time=True)
    bus.servos[0].set("return_delay_time", 0)
    bus.servos[1].set("return_delay_time", 0)
    (due, _), = bus.receive(encode(1, 0x02, bytes([36, 2])), now=10.0)
    assert due == pytest.approx(10.0 + 16e-5 + 2e-3)
    (due2, _), = bus.receive(encode(2, 0x02, bytes([36, 2])), now=10.0)  # the wire is free after 160 us: USB time is the adapter's
    assert due2 == pytest.approx(10.0 + 32e-5 + 2e-3)
    assert parse_faults("usb_latency_ms=1") == Faults(usb_latency_ms=1.0)
    with pytest.raises(FaultsError, match="usb-latency-ms"):
        Faults(usb_latency_ms=-1.0)


def test_thermal_model_and_fault_parsing() -> None:
    t = np.array([25.0, 25.0])
    for _ in range(1500):
        t = thermal_step(t, np.array([1.8, 0.0]), 1.0)
    assert t[0] == pytest.approx(135.0, abs=0.5) and t[1] == pytest.approx(25.0)
    assert parse_faults("drop=0.1,heat=2:71,silent=5:1.5") == Faults(drop=0.1, heat=(2, 71.0), silent=(5.0, 1.5))
    with pytest.raises(FaultsError, match="cannot read 'melt=1'; use drop="):
        parse_faults("melt=1")
    with pytest.raises(FaultsError, match="servo index 9 does not exist; use 0..5"):
        Faults(heat=(9, 70.0)).check_servos(6)
