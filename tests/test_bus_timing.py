"""DynamixelRobot on a simulated clock and a simulated bus whose every reply costs a fixed time (a USB adapter).

Deterministic: no wall clock. The driver measures the bus in ``torque_on``,
plans the tick's reads, and a 100 Hz loop (read, write, sleep: the runner's
order) must keep every tick, read every servo's position and load at least
every 100 ms, and still stop a blocked joint within the stated reaction time.
"""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest

from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.robot import ax18
from hilgait.robot.ax18 import REG
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.errors import LoadStop
from hilgait.robot.readplan import BusTooSlow
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.pty_rig import start_rig
from hilgait.trial.plan import TrialConfig
from hilgait.trial.runner import TrialRunner

ACTIVE = morphology("active")
TICK = 0.01
WRITE_S = 0.0003  # one SYNC_WRITE: no reply, no USB wait


class SimClock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


class _Port:
    is_open = False


class SimBus:
    """The ``Bus`` interface over six register tables; every reply costs ``reply_s`` of the clock, a write ``WRITE_S``."""

    def __init__(self, clock: SimClock, ids: tuple[int, ...], reply_s: float) -> None:
        self.clock, self.ids, self.reply_s = clock, ids, reply_s
        self.name, self.baud, self.retries = "sim", 1_000_000, 3
        self.port = _Port()
        self.table = {i: bytearray(ax18.TABLE_SIZE) for i in ids}
        for i in ids:
            self._set(i, "present_position", 512)
            self._set(i, "present_voltage", 120)
            self._set(i, "present_temperature", 30)
        self.reads: list[tuple[float, int, int]] = []  # (time, servo id, bytes)
        self.writes: list[float] = []  # goal SYNC_WRITE times
        self.blocked: int | None = None  # a servo that strains at its torque limit and cannot move
        self.reply_timeout_s: float | None = None

    def _set(self, i: int, name: str, value: int) -> None:
        r = REG[name]
        self.table[i][r.address : r.address + r.size] = int(value).to_bytes(r.size, "little")

    def open(self) -> None:
        self.port.is_open = True

    def close(self) -> None:
        self.port.is_open = False

    def expect_replies_within(self, read_s: float) -> None:
        self.reply_timeout_s = read_s

    def ping(self, servo_id: int) -> int | None:
        self.clock.t += self.reply_s
        return 18 if servo_id in self.table else None

    def read_bytes(self, servo_id: int, address: int, size: int, tolerate: int = 0) -> bytes:
        self.reads.append((self.clock.t, servo_id, size))
        self.clock.t += self.reply_s
        return bytes(self.table[servo_id][address : address + size])

    def read(self, servo_id: int, address: int, size: int) -> int:
        return int.from_bytes(self.read_bytes(servo_id, address, size), "little")

    def write(self, servo_id: int, address: int, size: int, value: int) -> None:
        self.clock.t += self.reply_s
        self.table[servo_id][address : address + size] = int(value).to_bytes(size, "little")

    def broadcast(self, address: int, size: int, value: int) -> None:
        self.sync_write(address, size, dict.fromkeys(self.ids, value))

    def sync_write(self, address: int, size: int, values: dict[int, int]) -> None:
        self.clock.t += WRITE_S
        if address == REG["goal_position"].address:
            self.writes.append(self.clock.t)
        for i, v in values.items():
            self.table[i][address : address + size] = int(v).to_bytes(size, "little")
            if address == REG["goal_position"].address and i != self.blocked:
                self._set(i, "present_position", v)  # an ideal servo: at its goal by the next read
        if self.blocked is not None:
            self._set(self.blocked, "present_load", 1023)  # full torque, CCW


def sim_robot(reply_s: float) -> tuple[DynamixelRobot, SimBus, SimClock]:
    clock = SimClock()
    robot = DynamixelRobot("sim", ACTIVE, clock=clock, torque_off_timeout_s=0.0)
    bus = SimBus(clock, robot.joint_map.ids, reply_s)
    robot.bus = bus  # type: ignore[assignment]
    return robot, bus, clock


def run_ticks(robot: DynamixelRobot, clock: SimClock, ticks: int, targets) -> tuple[list[float], list[np.ndarray]]:  # noqa: ANN001
    """The runner's order on the simulated clock: read, write the next targets, sleep to the next tick. Returns tick start lateness and read times."""
    t0 = clock.now()
    late, stamps = [], []
    for k in range(ticks):
        late.append(clock.now() - (t0 + k * TICK))
        state = robot.read()
        stamps.append(state.read_t)
        robot.write(targets(k))
        clock.sleep_until(t0 + (k + 1) * TICK)
    return late, stamps


def test_at_2_ms_a_transaction_every_write_is_on_its_tick_and_every_servo_is_read_every_100_ms() -> None:
    robot, bus, clock = sim_robot(0.002)
    with robot:
        plan = robot.plan
        assert plan.positions_per_tick == 4 and bus.reply_timeout_s == pytest.approx(0.002)
        assert np.isfinite(robot.read().position).all()  # the start pose: a first read reads every servo
        t0 = clock.now()
        late, stamps = run_ticks(robot, clock, 300, lambda k: np.full(6, 0.1 * math.sin(k / 20)))
    assert max(late) == 0.0  # every tick started on time: the reads never made a write late
    writes = np.array(bus.writes[-300:]) - t0
    assert np.all(writes - np.arange(300) * TICK < TICK)  # each tick's goals went out inside that tick
    read_t = np.array(stamps)
    for j in range(6):
        t = read_t[np.isfinite(read_t[:, j]), j]
        assert np.diff(t).max() <= 0.1 and t[0] - t0 <= 0.1
    health = {}
    for t, i, size in bus.reads:
        if size == 8 and t > t0:
            health.setdefault(i, []).append(t)
    assert sorted(health) == list(robot.joint_map.ids)
    assert all(np.diff(ts).max() <= 0.1 + 1e-9 for ts in health.values())  # load, voltage, temperature too


def test_at_16_ms_a_transaction_the_session_is_refused_with_the_fix() -> None:
    robot, bus, _ = sim_robot(0.016)
    with pytest.raises(BusTooSlow, match="latency timer to 1 ms") as err:
        with robot:
            pass
    assert "return delay" in err.value.hint and not bus.port.is_open  # torque off again, the port closed


def test_a_blocked_joint_is_stopped_within_the_stated_reaction_time_at_2_ms() -> None:
    robot, bus, clock = sim_robot(0.002)
    with robot:
        _, reaction = robot.plan.reaction(robot.safety.stall_s)
        run_ticks(robot, clock, 50, lambda k: np.zeros(6))
        bus.blocked = robot.joint_map.ids[2]
        blocked_at = clock.now()
        with pytest.raises(LoadStop):
            run_ticks(robot, clock, 1000, lambda k: np.full(6, 0.3))  # 0.3 rad away from where servo 3 is stuck
        took = clock.now() - blocked_at
    assert robot.safety.stall_s <= took <= reaction


@pytest.mark.realtime
def test_a_3_period_trial_at_2_ms_a_transaction_on_the_virtual_bus_is_valid_and_reads_every_servo() -> None:
    """Real pty, real SDK, a virtual bus adding 2 ms of USB time to every reply: completion and validity, not time.

    Real time is what it tests, so a busy host can make the rig process miss a reply: a trial lost for a reason that is
    not the gait's (the bus, an overrun) is walked again, up to 5 times, as a session would (the timing itself is tested
    on simulated time above). The torque-on (the first, and before a re-walk) measures the bus, and on a busy host it can
    refuse ("the bus is too slow", as it should): the test then waits 2 s and tries again, as an operator would.
    """
    outcome, log = None, None
    with start_rig("active", wire_time=True, faults=Faults(usb_latency_ms=2.0)) as rig:
        robot = DynamixelRobot(rig.port, ACTIVE, margin_ms=5.0)
        try:
            for _ in range(5):
                try:
                    robot.torque_on()  # measures the bus: the first open, and before a re-walk (the lost one may have left the legs limp)
                except BusTooSlow:
                    time.sleep(2.0)
                    continue
                assert robot.plan.positions_per_tick < 6  # round robin: not every position every tick
                runner = TrialRunner(robot, rig.odometer(), TrialConfig(periods=3, warmup_periods=0), move_s=0.3)
                outcome, log = asyncio.run(runner.run(default_genome(ACTIVE)))
                if outcome.valid or outcome.invalid is None or outcome.invalid.counts_as_attempt:
                    break
        finally:
            robot.torque_off()
    assert outcome is not None and log is not None, "the bus was refused as too slow at every attempt: the host stayed busy"
    assert outcome.valid, outcome.reason
    assert len(log.position_reads) == 6 and min(log.position_reads) > 0
    assert "position_read_hz" in log.summary()
