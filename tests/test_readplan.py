"""The read plan on a simulated bus: the gait keeps its tick, every servo is read often enough, a too-slow bus is refused."""

from __future__ import annotations

import pytest

from hilgait.robot.readplan import BusTiming, BusTooSlow, ReadSchedule, plan_reads

TICK = 0.01  # 100 Hz


def simulate(read_s: float, ticks: int = 300, servos: int = 6) -> tuple[list[float], dict[int, list[float]]]:
    """Drive the schedule on a clock where a write costs 0.3 ms and every read ``read_s``: write start times, read times per servo."""
    plan = plan_reads(BusTiming(write_s=0.0003, read_s=read_s), servos, TICK)
    schedule = ReadSchedule(plan)
    clock, writes, reads = 0.0, [], {i: [] for i in range(servos)}
    for k in range(ticks):
        clock = max(clock, k * TICK)  # wait for the tick
        writes.append(clock)
        clock += 0.0003
        positions, health = schedule.next_tick()
        for i in [health, *positions]:
            clock += read_s
            reads[i].append(clock)
    return writes, reads


@pytest.mark.parametrize("read_s", [0.0002, 0.001, 0.002, 0.004])
def test_every_write_is_on_its_tick_and_every_servo_is_read_every_100_ms(read_s: float) -> None:
    writes, reads = simulate(read_s)
    assert all(abs(t - k * TICK) < 1e-12 for k, t in enumerate(writes))  # never late
    for times in reads.values():
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert times[0] < 0.1 and max(gaps) <= 0.1 + 1e-12


def test_the_plan_says_its_rates() -> None:
    fast = plan_reads(BusTiming(0.0003, 0.0002), 6, TICK)
    assert fast.positions_per_tick == 6 and fast.position_hz == pytest.approx(100.0) and fast.telemetry_every == 1
    slow = plan_reads(BusTiming(0.0003, 0.002), 6, TICK)
    assert slow.positions_per_tick == 4 and slow.position_hz == pytest.approx(4 / 0.06) and slow.worst_position_gap_s == pytest.approx(0.02)
    assert "Hz" in slow.describe()
    assert slow.telemetry_hz == pytest.approx(100 / 6) and slow.health_gap_s == pytest.approx(0.06)
    heat, stall = slow.reaction(1.5)
    assert heat == pytest.approx(0.07) and stall == pytest.approx(1.63)
    one = plan_reads(BusTiming(0.0003, 0.008), 6, TICK)  # one read a tick: the health read, still every servo every 60 ms
    assert one.positions_per_tick == 1 and one.worst_position_gap_s == pytest.approx(0.06)


def test_the_schedule_reads_health_round_robin_and_positions_around_it() -> None:
    schedule = ReadSchedule(plan_reads(BusTiming(0.0003, 0.002), 6, TICK))
    ticks = [schedule.next_tick() for _ in range(6)]
    assert [h for _, h in ticks] == [0, 1, 2, 3, 4, 5]
    assert all(h not in p and len(p) == 3 for p, h in ticks)
    positions, health = schedule.next_tick()
    schedule.unread(positions[1:])  # the bus was slow: two did not fit
    assert schedule.next_tick()[0][0] == positions[1]


def test_a_bus_at_the_ftdi_default_latency_is_refused_with_the_fix() -> None:
    with pytest.raises(BusTooSlow, match="latency timer to 1 ms") as err:
        plan_reads(BusTiming(0.0003, 0.016), 6, TICK)
    assert "at least 10 Hz" in str(err.value)
    with pytest.raises(BusTooSlow, match="cannot keep a 10 ms tick"):
        plan_reads(BusTiming(0.012, 0.001), 6, TICK)
