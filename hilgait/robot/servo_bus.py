"""One Protocol 1.0 bus of AX-18As over dynamixel-sdk and pyserial: typed, retried transactions (``Bus``), the
bus's timing (``measure_bus``) and the servo scan (``scan``); the ``DynamixelRobot`` driver stands on it.

SDK work-arounds: ``AxPort`` accepts the AX's 200k/250k/400k baud rates that
``PortHandler.setBaudRate`` refuses, and replaces the packet timeout (the SDK's
module-global LATENCY_TIMER = 16 makes every timeout ~34 ms of busy spinning)
by the wire time plus the adapter's latency timer and a margin. A non-zero
error byte arrives with COMM_SUCCESS: the ``Bus`` turns it into ``ServoFault``.
Every request with a reply goes through ``Bus._once`` (the SDK's
``txRxPacket``), which takes a reply of the wrong shape (another length, a late
reply to an earlier request) or one the SDK cannot parse for a corrupt reply.
Timeouts, corrupt replies and checksum errors are retried ``retries`` times,
then ``BusError``.
"""

from __future__ import annotations

import termios
from dataclasses import dataclass

import numpy as np
import serial
from dynamixel_sdk import COMM_PORT_BUSY, COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncWrite, PacketHandler, PortHandler

from hilgait.clock import Clock, WallClock
from hilgait.robot import ax18
from hilgait.robot.ax18 import REG
from hilgait.robot.errors import BusError, ErrorBits, ServoFault
from hilgait.robot.protocol1 import BROADCAST_ID, PING, READ, WRITE
from hilgait.robot.readplan import BusTiming


class AxPort(PortHandler):
    """PortHandler that accepts every AX baud rate and waits only as long as the bus needs."""

    def __init__(self, port_name: str, latency_ms: float = 1.0, margin_ms: float = 2.0) -> None:
        super().__init__(port_name)
        self.latency_ms = latency_ms
        self.margin_ms = margin_ms
        self.reply_ms: float | None = None  # measured: twice the round trip replaces the latency-timer guess

    def getCFlagBaud(self, baudrate: int) -> int:  # noqa: N802 (SDK name)
        return baudrate if baudrate in ax18.BAUD_REGISTER else super().getCFlagBaud(baudrate)

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 (SDK name)
        # Reply bytes + an instruction's worth of bytes, the longest return delay (508 us),
        # the adapter's latency timer both ways, and a margin for the host.
        # Once the bus is measured: twice the measured round trip instead of the latency guess.
        self.packet_start_time = self.getCurrentTime()
        wait = 0.508 + 2.0 * self.latency_ms if self.reply_ms is None else self.reply_ms
        self.packet_timeout = self.tx_time_per_byte * (packet_length + 8) + wait + self.margin_ms


_RETRY = (COMM_RX_TIMEOUT, COMM_RX_CORRUPT)
# What parsing a reply can raise inside dynamixel-sdk 4.1: IndexError, and nothing else (a reply is a list of ints
# 0..255: no TypeError, ValueError or struct.error). Its ``ping`` and ``read1/2/4ByteTxRx`` index a READ's data
# without checking the reply's length (a late PING status taken for the model-number READ's reply is one such reply
# of the wrong length), so the Bus does not call them: it sends through ``txRxPacket`` and checks each reply's shape
# itself. ``rxPacket`` and ``txRxPacket`` check a length before they index (tests/test_bad_replies.py feeds them
# arbitrary bytes), but the lengths come off the wire: ``Bus._once`` still takes an IndexError for a corrupt reply.
_MALFORMED_REPLY = (IndexError,)
# The port itself failed (an unplugged adapter, a pty whose rig ended; termios.error from the input flush): BusError.
_PORT_FAILED = (OSError, termios.error, serial.SerialException)
HEALTH_BITS = int(ErrorBits.OVERHEATING | ErrorBits.INPUT_VOLTAGE | ErrorBits.OVERLOAD)
_CHECKSUM_BIT = int(ErrorBits.CHECKSUM)  # as a plain int: an int & an IntFlag builds a flag (~3 us), at every reply


class Bus:
    """One Protocol 1.0 bus: typed, retried reads and writes on top of dynamixel-sdk."""

    def __init__(self, port: str | AxPort, baud: int = 1_000_000, retries: int = 3, latency_ms: float = 1.0, margin_ms: float = 2.0) -> None:
        """``port``: a serial port's path, or an ``AxPort`` made elsewhere (an in-process loopback); the driver's timeouts apply to either."""
        ax18.baud_register(baud)  # validate: a clear error lists the AX rates
        if isinstance(port, AxPort):
            self.port = port
            port.latency_ms, port.margin_ms = latency_ms, margin_ms
        else:
            self.port = AxPort(port, latency_ms, margin_ms)
        self.name, self.baud, self.retries = self.port.getPortName(), baud, retries
        self.packet = PacketHandler(1.0)

    def open(self) -> None:
        try:
            self.port.baudrate = self.baud
            ok = self.port.setBaudRate(self.baud)
        except _PORT_FAILED as exc:
            raise BusError(f"cannot open {self.name}: {exc}; check the adapter is plugged in and you may use it (dialout group)") from None
        if not ok:
            raise BusError(f"cannot set {self.name} to {self.baud} baud")

    def close(self) -> None:
        if self.port.is_open:
            self.port.closePort()

    def _once(self, what: str, servo_id: int, instruction: int, params: list[int], reply_size: int) -> tuple[bytes, int, int]:
        """One request and its status through the SDK's ``txRxPacket``, as (reply parameters, result, error byte).

        Every request that has a reply goes through here. The reply must be this servo's status carrying exactly
        ``reply_size`` parameters: one of another shape (a late reply to an earlier request, a wrong length byte
        whose checksum happens to match) is ``COMM_RX_CORRUPT``, as is one the SDK cannot parse, and is retried
        by ``_call``. The SDK clears the receive buffer before it writes (``clearPort``), so bytes left behind
        by an earlier transaction (an extra byte, a stale reply) never reach this one. A failed port: ``BusError``.
        """
        request = [0, 0, servo_id, len(params) + 2, instruction, *params, 0]  # the SDK fills in header and checksum
        try:
            reply, result, error = self.packet.txRxPacket(self.port, request)
        except _MALFORMED_REPLY:
            return b"", COMM_RX_CORRUPT, 0
        except _PORT_FAILED as exc:
            raise BusError(f"{self.name}: {what} servo {servo_id}: port failed ({exc})") from None
        finally:
            self.port.is_using = False  # a transaction cut short (busy, an exception) leaves the SDK's flag set
        if result != COMM_SUCCESS:
            return b"", result, 0
        if len(reply) < reply_size + 6 or reply[3] != reply_size + 2:
            return b"", COMM_RX_CORRUPT, 0
        return bytes(reply[5 : 5 + reply_size]), result, error

    def _call(self, what: str, servo_id: int, instruction: int, params: list[int], reply_size: int, tolerate: int = 0) -> bytes:
        """One request with retries; returns the reply's parameters. Error bits in ``tolerate`` do not raise."""
        result, error, data = COMM_RX_TIMEOUT, 0, b""
        for _ in range(self.retries + 1):
            data, result, error = self._once(what, servo_id, instruction, params, reply_size)
            if result in _RETRY or result == COMM_PORT_BUSY or (result == COMM_SUCCESS and error & _CHECKSUM_BIT):
                continue
            break
        if result != COMM_SUCCESS:
            raise BusError(f"{self.name}: {what} servo {servo_id}: {self.packet.getTxRxResult(result)} after {self.retries + 1} tries; check power and cabling")
        if error & _CHECKSUM_BIT:
            raise BusError(f"{self.name}: {what} servo {servo_id}: checksum errors after {self.retries + 1} tries; check cabling")
        if error & 0x7F & ~tolerate:
            raise ServoFault(servo_id, error)
        return data

    def ping(self, servo_id: int) -> int | None:
        """Model number, or None when nothing answers or the reply is corrupt (one try: used for scanning)."""
        model = b""
        _, result, error = self._once("ping", servo_id, PING, [], 0)
        if result == COMM_SUCCESS:
            model, result, error = self._once("read the model number of", servo_id, READ, [REG["model_number"].address, 2], 2)
        if result != COMM_SUCCESS:
            return None
        if error & 0x7F:
            raise ServoFault(servo_id, error)
        return int.from_bytes(model, "little")

    def read(self, servo_id: int, address: int, size: int) -> int:
        return int.from_bytes(self.read_bytes(servo_id, address, size), "little")

    def read_bytes(self, servo_id: int, address: int, size: int, tolerate: int = 0) -> bytes:
        return self._call(f"read {size} B at {address} from", servo_id, READ, [address, size], size, tolerate)

    def write(self, servo_id: int, address: int, size: int, value: int) -> None:
        self._call(f"write {size} B at {address} to", servo_id, WRITE, [address, *int(value).to_bytes(size, "little")], 0)

    def broadcast(self, address: int, size: int, value: int) -> None:
        """Write every servo at once (no reply)."""
        self.port.is_using = False
        try:
            self.packet.writeTxOnly(self.port, BROADCAST_ID, address, size, list(int(value).to_bytes(size, "little")))
        except _PORT_FAILED as exc:
            raise BusError(f"{self.name}: broadcast write failed ({exc})") from None
        finally:
            self.port.is_using = False

    def expect_replies_within(self, read_s: float) -> None:
        """Wait for a reply twice the measured round trip ``read_s`` (plus the margin), not the latency-timer guess."""
        self.port.reply_ms = max(2.0 * read_s * 1e3, 2.5)  # never below the 1 ms latency timer's 0.5 + 2 x 1 ms

    def sync_write(self, address: int, size: int, values: dict[int, int]) -> None:
        """One SYNC_WRITE packet carrying ``values`` (servo ID -> register value)."""
        group = GroupSyncWrite(self.port, self.packet, address, size)
        for servo_id, value in values.items():
            group.addParam(servo_id, list(int(value).to_bytes(size, "little")))
        try:
            result = group.txPacket()
        except _PORT_FAILED as exc:
            self.port.is_using = False
            raise BusError(f"{self.name}: sync write failed ({exc})") from None
        self.port.is_using = False
        if result != COMM_SUCCESS:
            raise BusError(f"{self.name}: sync write failed: {self.packet.getTxRxResult(result)}")


@dataclass(frozen=True)
class ServoInfo:
    id: int
    model: int
    firmware: int
    baud: float
    return_delay_us: int
    cw_limit: int
    ccw_limit: int
    temperature_c: float
    voltage_v: float
    torque_enabled: bool


def measure_bus(bus: Bus, servo_ids: list[int], clock: Clock | None = None, reads: int = 12) -> BusTiming:
    """Median time of one position READ and of one SYNC_WRITE on this bus (adapter, latency timer, return delay), on ``clock``.

    The write is of the LED register, off: the same packet shape as the goals, with no effect on the servo.
    """
    now = (clock or WallClock()).now
    read_s, write_s = [], []
    for k in range(reads):
        i = servo_ids[k % len(servo_ids)]
        t0 = now()
        bus.read(i, REG["present_position"].address, 2)
        read_s.append(now() - t0)
        t0 = now()
        bus.sync_write(REG["led"].address, 1, dict.fromkeys(servo_ids, 0))
        write_s.append(now() - t0)
    return BusTiming(write_s=float(np.median(write_s)), read_s=float(np.median(read_s)))


def scan(bus: Bus, ids: range | tuple[int, ...] = range(0, 254), tries: int = 2) -> list[ServoInfo]:
    """Ping ``ids`` (each up to ``tries`` times: one lost reply must not hide a servo) and describe each that answers."""
    found = []
    for i in ids:
        model = next((m for m in (bus.ping(i) for _ in range(tries)) if m is not None), None)
        if model is None:
            continue
        found.append(ServoInfo(
            id=i, model=model, firmware=bus.read(i, 2, 1), baud=ax18.baud_from_register(bus.read(i, 4, 1)),
            return_delay_us=2 * bus.read(i, 5, 1), cw_limit=bus.read(i, 6, 2), ccw_limit=bus.read(i, 8, 2),
            temperature_c=float(bus.read(i, 43, 1)), voltage_v=bus.read(i, 42, 1) / 10.0, torque_enabled=bool(bus.read(i, 24, 1)),
        ))
    return found
