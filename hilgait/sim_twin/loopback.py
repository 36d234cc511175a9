"""``LoopbackPort``: a dynamixel-sdk ``PortHandler`` wired to a ``VirtualBus`` in this process: no pty, no OS serial.

The SDK's own packet code runs unchanged on top of it (``PacketHandler``,
``GroupSyncWrite``, the driver's ``Bus``). ``writePort`` hands the bytes to
the bus at ``clock.now()``; each reply the bus returns arrives at its due time
(the bus's wire-time model: bytes at the baud rate, the servo's return delay,
the USB adapter's ``usb_latency_ms``). ``readPort`` returns what has arrived;
when nothing has, it waits on ``clock`` for the next reply or the packet
timeout, whichever comes first, so on a ``SimClock`` a transaction costs
exactly its modeled time and no wall time (a ``WallClock`` works too: it
really waits). Packet timeouts are measured on ``clock``, never on
``time.time()`` as the SDK's are.

Use it alone (a bus-level test)::

    clock = SimClock()
    bus = VirtualBus((1, 2, 3), wire_time=True)
    port = LoopbackPort(bus, clock)
    port.openPort()                          # or DynamixelRobot(port, morph, clock=clock)
    PacketHandler(1.0).ping(port, 1)         # -> (18, COMM_SUCCESS, 0)

Bad bytes, two ways:

* ``port.feed(raw, at=None)``: ``raw`` arrives at ``at`` (default now) as if
  it came down the wire: stale or garbled bytes waiting in the receive buffer.
  The SDK clears the buffer before every write, so bytes meant to be waiting
  *after* a request (a late reply arriving behind a broadcast) are given
  through ``tamper``.
* ``port.tamper = fn``: every write calls ``fn(request, replies, now)`` with the
  bytes written and the bus's ``[(due, reply_bytes)]`` (empty for a broadcast);
  what it returns is sent instead: cut a reply at any byte, change its length
  byte, ID or checksum, append a byte, drop it, or add garbage after a broadcast.

Anything with ``receive(data, now) -> [(due, bytes)]`` can stand behind the
port (``VirtualBus``, or the in-process rig, which also drives physics).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from typing import Protocol

import serial

from hilgait.clock import Clock
from hilgait.robot.servo_bus import AxPort

Replies = list[tuple[float, bytes]]
Tamper = Callable[[bytes, Replies, float], Replies]


class Transceiver(Protocol):
    """The far end of the wire: the bytes the host wrote at ``now`` -> ``[(due time, reply bytes)]``."""

    def receive(self, data: bytes, now: float) -> Replies: ...


class LoopbackPort(AxPort):
    """A ``PortHandler`` (the driver's ``AxPort``, every AX baud rate) whose wire is ``bus``, timed on ``clock``."""

    def __init__(self, bus: Transceiver, clock: Clock, name: str = "loopback", latency_ms: float = 1.0, margin_ms: float = 2.0) -> None:
        super().__init__(name, latency_ms, margin_ms)
        self.bus, self.clock = bus, clock
        self.tamper: Tamper | None = None
        self._in_flight: list[tuple[float, int, bytes]] = []  # (due, order, bytes): on the wire, not yet arrived
        self._order = 0
        self._rx = bytearray()  # arrived, not yet read
        self.writes = 0  # packets written (a test's count of bus traffic)

    # -- the wire ------------------------------------------------------------------
    def feed(self, raw: bytes, at: float | None = None) -> None:
        """``raw`` arrives at ``at`` (clock seconds, default now), whoever asked: bad bytes for a test."""
        self._send(self.clock.now() if at is None else at, bytes(raw))

    def _send(self, due: float, raw: bytes) -> None:
        heapq.heappush(self._in_flight, (due, self._order, raw))
        self._order += 1

    def _arrive(self) -> None:
        now = self.clock.now()
        while self._in_flight and self._in_flight[0][0] <= now:
            self._rx += heapq.heappop(self._in_flight)[2]

    # -- PortHandler ------------------------------------------------------------
    def setupPort(self, cflag_baud: int) -> bool:  # noqa: N802 (SDK name)
        self.is_open = True
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0  # ms, as the SDK computes it
        self.clearPort()
        return True

    def closePort(self) -> None:  # noqa: N802
        self.is_open = False  # replies on the wire still arrive; opening again clears them

    def clearPort(self) -> None:  # noqa: N802
        self._arrive()
        self._rx.clear()

    def getBytesAvailable(self) -> int:  # noqa: N802
        self._arrive()
        return len(self._rx)

    def writePort(self, packet: list[int] | bytes) -> int:  # noqa: N802
        if not self.is_open:
            raise serial.SerialException(f"{self.port_name}: the port is not open")
        data, now = bytes(packet), self.clock.now()
        replies = self.bus.receive(data, now)
        if self.tamper is not None:
            replies = self.tamper(data, list(replies), now)
        for due, raw in replies:
            self._send(due, raw)
        self.writes += 1
        return len(data)

    def readPort(self, length: int) -> bytes:  # noqa: N802
        if not self.is_open:
            raise serial.SerialException(f"{self.port_name}: the port is not open")
        if length <= 0:
            return b""  # as pyserial: the SDK asks for a negative count after a length byte of 0 or 1
        self._arrive()
        if not self._rx:
            deadline = self._deadline_s()
            due = self._in_flight[0][0] if self._in_flight else None
            if due is not None and due <= deadline:
                self.clock.sleep_until(due)
                self._arrive()
            elif self.clock.now() < deadline:
                self.clock.sleep_until(deadline)
        out = bytes(self._rx[:length])
        del self._rx[:length]
        return out

    # -- timeouts on the clock ------------------------------------------------------
    def getCurrentTime(self) -> float:  # noqa: N802
        return self.clock.now() * 1e3  # ms, the SDK's unit

    def _deadline_s(self) -> float:
        return (self.packet_start_time + self.packet_timeout) * 1e-3

    def isPacketTimeout(self) -> bool:  # noqa: N802
        # ``>=``, on the same number readPort waited for: a clock set exactly to the deadline has timed out.
        if self.clock.now() >= self._deadline_s():
            self.packet_timeout = 0
            return True
        return False
