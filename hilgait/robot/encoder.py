"""The hub encoder: its serial line protocol, a pyserial reader and an ``Odometer`` over it.

Line protocol (version 1), one ASCII line per sample, 250 Hz by default::

    $TTTTTTTT,CCCCCCCC*KK\\n

``T`` is the microcontroller's ``micros()`` at the sample (uint32, 8 upper-case
hex digits, wraps every 71.6 min), ``C`` the quadrature count (uint32 two's
complement of the signed count, 8 hex digits, wraps), ``KK`` the CRC-8
(polynomial 0x07, init 0) of the 17 characters between ``$`` and ``*``, two hex
digits. 22 bytes a line: 5.5 kB/s at 250 Hz fits 115200 baud with room. A line
that is not exactly this shape or whose CRC fails is garbage and is counted,
never used; a partial line (a reconnect mid-line) fails the same way.

Host side: counts and device time are unwrapped by modular differences; the
device clock is mapped to the host clock by the smallest observed
``arrival - device time`` (the least-delayed line bounds the transport
latency), allowed to rise by 200 ppm to follow crystal drift. After a serial
error the reader closes the port and reopens it every ``reconnect_s``; if the
device time then continues (the board did not reset) the count is continuous,
otherwise (a reset restarts micros() and the count) a new *epoch* begins: the
angle is re-anchored at the last known angle and ``epoch`` increments, so a
fusion filter knows the encoder's zero moved.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from hilgait.clock import Clock, WallClock
from hilgait.robot.interface import HubReading

WRAP = 1 << 32
DRIFT_PPM = 200.0
_LINE = re.compile(rb"\$([0-9A-F]{8},[0-9A-F]{8})\*([0-9A-F]{2})")


class StaleOdometry(RuntimeError):
    """No fresh hub measurement within the timeout: the trial cannot be scored."""


def _crc8_bitwise(data: bytes) -> int:
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


_CRC8 = bytes(_crc8_bitwise(bytes((b,))) for b in range(256))  # the CRC of each byte value: one lookup a byte


def crc8(data: bytes) -> int:
    """CRC-8, polynomial x^8 + x^2 + x + 1 (0x07), init 0, no reflection (CRC-8/SMBUS); table-driven (250 lines a second)."""
    crc = 0
    for byte in data:
        crc = _CRC8[crc ^ byte]
    return crc


def format_line(t_us: int, count: int) -> bytes:
    """One protocol line for device time ``t_us`` and signed ``count`` (both taken modulo 2^32)."""
    body = f"{t_us % WRAP:08X},{count % WRAP:08X}".encode()
    return b"$" + body + f"*{crc8(body):02X}\n".encode()


def parse_line(line: bytes) -> tuple[int, int] | None:
    """``(t_us, count)`` as uint32 from one line, or None if it is garbage.

    Bytes before the line's last ``$`` are ignored (noise on an idle line), so
    only the line itself must be whole.
    """
    m = _LINE.fullmatch(line[line.rfind(b"$") :].strip())
    if m is None or int(m.group(2), 16) != crc8(m.group(1)):
        return None
    t, c = m.group(1).split(b",")
    return int(t, 16), int(c, 16)


def wrap_delta(new: int, old: int) -> int:
    """Signed difference new - old of two uint32 counters, assuming |change| < 2^31."""
    return (new - old + WRAP // 2) % WRAP - WRAP // 2


@dataclass(frozen=True)
class EncoderSample:
    """One hub angle from the encoder, on the host clock."""

    t: float  # s, host clock
    angle: float  # rad, unwrapped, positive = walking forward
    epoch: int  # increments when the device reset and the angle was re-anchored


@dataclass
class EncoderStats:
    lines: int = 0
    garbage: int = 0
    reconnects: int = 0
    epochs: int = 0
    errors: list[str] = field(default_factory=list)


class HubEncoder:
    """Read the hub encoder on ``port``; an ``Odometer`` (``read``) and a measurement stream (``poll``).

    ``counts_per_lap`` is signed: negative when the count falls while the robot
    walks forward. ``read`` raises ``StaleOdometry`` when the newest sample is
    older than ``stale_s``. ``opener`` makes the serial port (default
    ``serial.Serial``); tests and the twin use the real one over a pty.
    """

    def __init__(
        self,
        port: str,
        counts_per_lap: float,
        path_radius: float = 0.55,
        baudrate: int = 115200,
        stale_s: float = 0.1,
        reconnect_s: float = 0.5,
        clock: Clock | None = None,
        opener: Callable[..., serial.Serial] = serial.Serial,
    ) -> None:
        if not math.isfinite(counts_per_lap) or abs(counts_per_lap) < 1:
            raise ValueError(f"counts_per_lap must be a finite number with |value| >= 1, got {counts_per_lap}: run `hilgait calibrate hub --encoder PORT`")
        if not path_radius > 0:
            raise ValueError(f"path_radius must be > 0 m, got {path_radius}")
        self.port = port
        self.counts_per_lap = float(counts_per_lap)
        self.path_radius = float(path_radius)
        self.sigma_angle = 2 * math.pi / abs(self.counts_per_lap) / math.sqrt(12.0)  # quantization, rad
        self._baud, self._stale_s, self._reconnect_s = baudrate, stale_s, reconnect_s
        self._clock = clock or WallClock()
        self._opener = opener
        self._serial: serial.Serial | None = None
        self._next_open = -math.inf
        self._buf = b""
        self._last_raw: tuple[int, int] | None = None  # last (t_us, count) uint32
        self._dev_t = 0.0  # s, unwrapped device time of the last sample
        self._count = 0  # unwrapped count since the epoch began
        self._anchor = 0.0  # rad, angle at the start of the epoch
        self._offset = math.inf  # s, host - device time
        self._offset_t = 0.0
        self._epoch = 0
        self._gap = False  # a reconnect happened since the last sample
        self._last: EncoderSample | None = None
        self.stats = EncoderStats()

    # -- connection ---------------------------------------------------------
    def _ensure_open(self, now: float) -> bool:
        if self._serial is not None:
            return True
        if now < self._next_open:
            return False
        self._next_open = now + self._reconnect_s
        try:
            self._serial = self._opener(self.port, self._baud, timeout=0)
        except (serial.SerialException, OSError) as exc:
            self.stats.errors.append(f"open {self.port}: {exc}")
            return False
        if self._last_raw is not None:
            self.stats.reconnects += 1
            self._gap = True
        self._buf = b""
        return True

    def _drop(self, exc: Exception) -> None:
        self.stats.errors.append(f"read {self.port}: {exc}")
        if self._serial is None:
            return
        try:
            self._serial.close()
        except (serial.SerialException, OSError):
            pass
        self._serial = None
        self._next_open = self._clock.now() + self._reconnect_s

    def open(self) -> bool:
        """Open the port now (``poll`` also does, lazily); False if it cannot be opened yet."""
        return self._ensure_open(self._clock.now())

    def close(self) -> None:
        if self._serial is not None:
            self._serial.close()
            self._serial = None

    def __enter__(self) -> HubEncoder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- samples ------------------------------------------------------------
    @property
    def last_raw_count(self) -> int | None:
        """The last raw uint32 count the board sent (None before its first line): what counts-per-lap calibration reads."""
        return None if self._last_raw is None else self._last_raw[1]

    def poll(self) -> list[EncoderSample]:
        """Every new sample since the last call, oldest first (never blocks)."""
        now = self._clock.now()
        if not self._ensure_open(now) or self._serial is None:
            return []
        try:
            data = self._serial.read(max(self._serial.in_waiting, 1))
        except (serial.SerialException, OSError) as exc:
            self._drop(exc)
            return []
        now = self._clock.now()
        *lines, self._buf = (self._buf + data).split(b"\n")
        if len(self._buf) > 64:  # no newline in sight: noise, not a line
            self.stats.garbage += 1
            self._buf = b""
        out = []
        for line in lines:
            raw = parse_line(line)
            if raw is None:
                self.stats.garbage += bool(line.strip())
                continue
            self.stats.lines += 1
            out.append(self._sample(raw, now))
        if out:
            self._last = out[-1]
        return out

    def _sample(self, raw: tuple[int, int], now: float) -> EncoderSample:
        t_us, count = raw
        if self._last_raw is None:
            self._dev_t, self._count = t_us * 1e-6, 0
        else:
            dt_us = wrap_delta(t_us, self._last_raw[0])
            host_gap = now - (self._dev_t + self._offset)
            reset = dt_us < 0 or (self._gap and abs(dt_us * 1e-6 - host_gap) > 0.5)
            if reset:
                # The board restarted: its clock and count began again. Keep the angle, start an epoch.
                self._anchor = self._angle()
                self._epoch += 1
                self.stats.epochs = self._epoch
                self._count = 0
                self._dev_t = t_us * 1e-6
                self._offset = math.inf
            else:
                self._dev_t += dt_us * 1e-6
                self._count += wrap_delta(count, self._last_raw[1])
        self._gap = False
        self._last_raw = raw
        lag = now - self._dev_t
        drifted = self._offset + DRIFT_PPM * 1e-6 * max(self._dev_t - self._offset_t, 0.0)
        if lag <= drifted:
            self._offset, self._offset_t = lag, self._dev_t
        else:
            self._offset, self._offset_t = drifted, self._dev_t
        return EncoderSample(t=self._dev_t + self._offset, angle=self._angle(), epoch=self._epoch)

    def _angle(self) -> float:
        # angle = anchor + 2 pi * counts / counts_per_lap
        return self._anchor + 2 * math.pi * self._count / self.counts_per_lap

    # -- Odometer -----------------------------------------------------------
    def read(self) -> HubReading:
        """The newest sample as a ``HubReading``; ``StaleOdometry`` if none arrived within ``stale_s``."""
        self.poll()
        now = self._clock.now()
        if self._last is None or now - self._last.t > self._stale_s:
            age = "no sample yet" if self._last is None else f"last sample {now - self._last.t:.3f} s ago"
            state = "connected" if self._serial is not None else "disconnected, reconnecting"
            raise StaleOdometry(f"hub encoder on {self.port} is stale ({age}, {state}); check the cable and the board")
        s = self._last
        return HubReading(t=s.t, angle=s.angle, arc=self.path_radius * s.angle, sigma=self.path_radius * self.sigma_angle)
