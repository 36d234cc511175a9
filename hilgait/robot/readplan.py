"""How much of a control tick the AX-18 bus can spend reading, and which servo to read when.

The AX-18 has no SYNC_READ: every position, load or temperature is one READ
round trip per servo, and on a USB adapter each round trip pays the adapter's
frame time (1-2 ms at a 1 ms latency timer, ~16 ms at the FTDI default).
Goals always go out, every tick, in one SYNC_WRITE (no reply, cheap); reads
fill what is left of the tick:

    reads per tick  r = floor((tick - write - margin) / read)

positions round-robin over the servos when ``r`` < servos, one servo's
telemetry (temperature, voltage, load) when a slot is left over, and never a
read that would make the next write late. The safety checks need every
servo's position and load at least every ``1 / min_servo_hz`` s; a bus too
slow for that is refused with the fix named (``BusTooSlow``).

    per-servo position rate  f = r_pos / (servos x tick)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hilgait.errors import UserError

MIN_SERVO_HZ = 10.0  # every servo's position and load at least every 100 ms: the stall watch's input
FIX = (
    "set the adapter's USB latency timer to 1 ms (udev/99-hilgait-usb-serial.rules, or `echo 1 | sudo tee "
    "/sys/bus/usb-serial/devices/ttyUSB*/latency_timer`), the servos' return delay to 0 (`hilgait doctor` does it) and 1 Mbps"
)


class BusTooSlow(UserError):
    """The bus cannot keep the gait's tick with the reads the safety checks need."""


@dataclass(frozen=True)
class BusTiming:
    """Measured costs on this bus (s): one SYNC_WRITE of the goals, one READ round trip."""

    write_s: float
    read_s: float


@dataclass(frozen=True)
class ReadPlan:
    """What one tick does: how many READs fit, and how often each servo and its telemetry are read."""

    tick_s: float
    servos: int
    reads_per_tick: int  # READ round trips that fit in a tick after the write
    positions_per_tick: int  # of them, position reads (round robin when < servos)
    telemetry_every: int  # ticks between two telemetry reads (one servo each); 0 = none fit
    slack_s: float  # tick time left after the write and the reads

    @property
    def position_hz(self) -> float:
        """How often each servo's position is read."""
        return self.positions_per_tick / (self.servos * self.tick_s)

    @property
    def telemetry_hz(self) -> float:
        """How often each servo's telemetry is read."""
        return 0.0 if self.telemetry_every == 0 else 1.0 / (self.servos * self.telemetry_every * self.tick_s)

    @property
    def worst_position_gap_s(self) -> float:
        """The longest time a servo goes unread: what adds to the stall watch's reaction time."""
        return math.ceil(self.servos / self.positions_per_tick) * self.tick_s

    def describe(self) -> str:
        return (
            f"{self.reads_per_tick} reads a {self.tick_s * 1e3:.0f} ms tick: each servo's position at {self.position_hz:.0f} Hz, "
            f"telemetry at {self.telemetry_hz:.1f} Hz, {self.slack_s * 1e3:.1f} ms slack"
        )


def plan_reads(timing: BusTiming, servos: int, tick_s: float, margin_s: float = 1e-3, min_servo_hz: float = MIN_SERVO_HZ) -> ReadPlan:
    """The reads one tick can afford on this bus; ``BusTooSlow`` (with the fix) when the gait or the safety checks cannot be kept."""
    budget = tick_s - timing.write_s - margin_s
    if budget < 0:
        raise BusTooSlow(
            f"the bus cannot keep a {tick_s * 1e3:.0f} ms tick: one goal write takes {timing.write_s * 1e3:.1f} ms", FIX,
        )
    reads = int(budget // timing.read_s) if timing.read_s > 0 else servos + 1
    positions = min(reads, servos)
    if positions == 0 or positions / (servos * tick_s) < min_servo_hz:
        rate = positions / (servos * tick_s)
        raise BusTooSlow(
            f"the bus is too slow for the safety checks: a read takes {timing.read_s * 1e3:.1f} ms, so each of {servos} servos would be read "
            f"at {rate:.0f} Hz (at least {min_servo_hz:.0f} Hz needed)", FIX,
        )
    telemetry_every = 1 if reads > positions else 0  # a spare read each tick: one servo's telemetry
    slack = budget + margin_s - (positions + telemetry_every) * timing.read_s
    return ReadPlan(tick_s, servos, reads, positions, telemetry_every, slack)


class ReadSchedule:
    """Which servos to read in each tick under a ``ReadPlan``: positions round robin, then telemetry round robin."""

    def __init__(self, plan: ReadPlan) -> None:
        self.plan = plan
        self._next_position = 0
        self._next_telemetry = 0
        self._tick = 0

    def next_tick(self) -> tuple[list[int], int | None]:
        """(servo indices whose position to read, the servo index whose telemetry to read or None), for the coming tick."""
        n, k = self.plan.servos, self.plan.positions_per_tick
        positions = [(self._next_position + i) % n for i in range(k)]
        self._next_position = (self._next_position + k) % n
        telemetry = None
        if self.plan.telemetry_every and self._tick % self.plan.telemetry_every == 0:
            telemetry = self._next_telemetry
            self._next_telemetry = (self._next_telemetry + 1) % n
        self._tick += 1
        return positions, telemetry
