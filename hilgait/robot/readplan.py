"""How much of a control tick the AX-18 bus can spend reading, and which servo to read when.

The AX-18 has no SYNC_READ: every position, load or temperature is one READ
round trip per servo, and on a USB adapter each round trip pays the adapter's
frame time (1-2 ms at a 1 ms latency timer, ~16 ms at the FTDI default).
Goals always go out, every tick, in one SYNC_WRITE (no reply, cheap); reads
fill what is left of the tick:

    reads per tick  r = floor((tick - write - margin) / read)

The first read of every tick is one servo's health (one 8-byte READ from
present position: position, speed, load, voltage, temperature), round robin,
so telemetry rides on a position read and costs 60 us of wire, not a USB
round trip; the other ``r - 1`` reads are positions, round robin over the
remaining servos, each only while it still fits before the next write. So

    per-servo position rate  f = min(r, servos) / (servos x tick)
    per-servo health rate    h = 1 / (servos x tick)          (16.7 Hz: 6 servos, 100 Hz)

and every servo's position and load are read at least every servos x tick
(60 ms) whatever the bus does, as long as one READ fits in a tick. The
safety checks need every servo's position and load at least every
``1 / min_servo_hz`` s (100 ms); a bus too slow for that, or too slow to
send the goals every tick, is refused with the fix named (``BusTooSlow``).

Worst-case reaction times (``ReadPlan.reaction``), from the moment the
condition holds to the stop, g = servos x tick the health gap:

    heat, voltage   g + tick                                  (70 ms)
    blocked joint   stall_s + 2 g + tick                      (1.63 s at stall_s = 1.5 s)

(the first straining reading comes up to g late, the stall must last
stall_s of the servo's own readings, and the reading that proves it comes up
to g after that).
"""

from __future__ import annotations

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
    positions_per_tick: int  # servos whose position one tick reads (round robin when < servos); the health read is one of them
    telemetry_every: int  # ticks between two health reads (one servo each): 1, it rides on a position read
    slack_s: float  # tick time left after the write and the reads
    read_s: float = 0.0  # the measured READ round trip the plan was made for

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
        """The longest time a servo's position goes unread (on the schedule, 2 x servos ticks simulated)."""
        schedule, last, worst = ReadSchedule(self), [0] * self.servos, 0
        for k in range(1, 2 * self.servos * self.servos + 1):
            positions, health = schedule.next_tick()
            for i in [health, *positions]:
                worst = max(worst, k - last[i])
                last[i] = k
        return worst * self.tick_s

    @property
    def health_gap_s(self) -> float:
        """The longest time a servo's load, voltage and temperature go unread: servos x tick."""
        return self.servos * self.telemetry_every * self.tick_s

    def reaction(self, stall_s: float) -> tuple[float, float]:
        """Worst-case (heat or voltage, blocked joint) reaction times in s: g + tick, stall_s + 2 g + tick."""
        g = self.health_gap_s
        return g + self.tick_s, stall_s + 2.0 * g + self.tick_s

    def describe(self, stall_s: float = 1.5) -> str:
        heat, stall = self.reaction(stall_s)
        return (
            f"{self.reads_per_tick} reads a {self.tick_s * 1e3:.0f} ms tick: each servo's position at {self.position_hz:.0f} Hz, "
            f"telemetry at {self.telemetry_hz:.1f} Hz, {self.slack_s * 1e3:.1f} ms slack; "
            f"stops heat or voltage within {heat * 1e3:.0f} ms, a blocked joint within {stall:.2f} s"
        )


def reply_timeout_ms(read_s: float, margin_ms: float = 2.0) -> float:
    """How long to wait for one reply beyond its wire time: twice the measured round trip plus a margin (never a fixed latency guess)."""
    return 2.0 * read_s * 1e3 + margin_ms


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
    slack = budget + margin_s - positions * timing.read_s
    return ReadPlan(tick_s, servos, reads, positions, 1, slack, timing.read_s)


class ReadSchedule:
    """Which servos to read in each tick under a ``ReadPlan``: one health read round robin, then positions round robin."""

    def __init__(self, plan: ReadPlan) -> None:
        self.plan = plan
        self._next_position = 0
        self._next_health = 0

    def next_tick(self) -> tuple[list[int], int]:
        """(servo indices whose position to read after the health read, in order; the servo index whose health to read first)."""
        n = self.plan.servos
        health = self.next_health()
        positions: list[int] = []
        p = self._next_position
        while len(positions) < min(self.plan.positions_per_tick, n) - 1:
            if p != health:
                positions.append(p)
            p = (p + 1) % n
        self._next_position = p
        return positions, health

    def next_health(self) -> int:
        """The servo whose health to read next (a tick that only writes reads one too)."""
        health = self._next_health
        self._next_health = (health + 1) % self.plan.servos
        return health

    def unread(self, positions: list[int]) -> None:
        """The tail of this tick's positions that did not fit (the bus was slower than planned): they come first next tick."""
        if positions:
            self._next_position = positions[0]
