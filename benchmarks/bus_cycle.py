"""AX-18 bus benchmark: the 100 Hz gait on the virtual bus at 0, 1, 2, 4 and 16 ms of USB time per transaction.

DynamixelRobot through dynamixel-sdk against the virtual rig, wire time at
1 Mbps, return delay 0, 6 servos, plus ``usb_latency_ms`` on every reply (what
a USB adapter adds). For each delay:

1. the driver measures the bus and plans (``torque_on``), or refuses with the fix;
2. a 100 Hz tick in the runner's order (read, write the next goals, sleep on
   the WallClock) for ``--ticks`` ticks: tick-start lateness p50/p99, each
   servo's position read rate, each servo's telemetry (health read) rate, with
   the load average of the machine at the time.

At 0 ms also the driver's cycle (``read()`` + ``write()``: one write and all 6
positions, the health read among them) against the bare SDK loop (one
GroupSyncWrite + 6 read2ByteTxRx) on the same port in the same run, in
alternating blocks so both see the same machine.

Usage: python benchmarks/bus_cycle.py [--ticks 500] [--cycles 2000] [--delays 0,1,2,4,16]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from dynamixel_sdk import GroupSyncWrite

from hilgait.morphology import morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.readplan import BusTooSlow
from hilgait.sim_twin.pty_rig import start_rig

TICK = 0.01


def gait_ticks(robot: DynamixelRobot, ticks: int) -> dict[str, float]:
    """The runner's order on the wall clock; returns lateness percentiles (ms) and per-servo read rates (Hz)."""
    clock = robot.clock
    q = robot.read().position  # the start pose: every servo
    n = len(q)
    late, positions, health = [], np.zeros(n), np.zeros(n)
    seen = robot.latest_telemetry().sampled_t.copy()
    t0 = clock.now() + TICK
    for k in range(ticks):
        due = t0 + k * TICK
        clock.sleep_until(due)
        late.append(clock.now() - due)
        state = robot.read()
        positions += np.isfinite(state.position)
        robot.write(q)
        sampled = robot.latest_telemetry().sampled_t
        health += sampled > seen
        seen = sampled.copy()
    span = clock.now() - t0
    lateness = np.abs(np.array(late)) * 1e3
    return {
        "p50_ms": float(np.percentile(lateness, 50)), "p99_ms": float(np.percentile(lateness, 99)),
        "position_hz_min": float(positions.min() / span), "position_hz_mean": float(positions.mean() / span),
        "telemetry_hz_min": float(health.min() / span),
    }


def cycle_ratio(robot: DynamixelRobot, cycles: int, blocks: int = 6) -> tuple[float, float]:
    """Cycles per second of the driver (read + write) and of the bare SDK loop (sync write + 6 position reads), alternating blocks."""
    port, ph, ids = robot.bus.port, robot.bus.packet, robot.joint_map.ids
    q = robot.read().position
    goals = [list(int(g).to_bytes(2, "little")) for g in robot.goal_ticks(q)]
    driver, bare = [], []
    per = max(1, cycles // blocks)
    for _ in range(blocks):
        t = time.perf_counter()
        for _ in range(per):
            robot.read()
            robot.write(q)
        driver.append((time.perf_counter() - t) / per)
        t = time.perf_counter()
        for _ in range(per):
            group = GroupSyncWrite(port, ph, 30, 2)
            for i, g in zip(ids, goals):
                group.addParam(i, g)
            group.txPacket()
            for i in ids:
                ph.read2ByteTxRx(port, i, 36)
        bare.append((time.perf_counter() - t) / per)
    return 1.0 / float(np.median(driver)), 1.0 / float(np.median(bare))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--delays", default="0,1,2,4,16", help="ms of USB time per transaction")
    args = ap.parse_args()
    morph = morphology("active")
    print(f"{'USB ms':>6} | {'plan':<60} | {'late p50':>8} {'p99':>6} | {'pos Hz/servo':>12} | {'tel Hz/servo':>12} | load avg")
    with start_rig("active", wire_time=True) as rig:
        for delay in (float(d) for d in args.delays.split(",")):
            rig.inject(usb_latency_ms=delay)
            robot = DynamixelRobot(rig.port, morph, retries=10, margin_ms=5.0)  # a loaded shared host can stall the rig for ms
            try:
                with robot:
                    plan = robot.plan
                    r = gait_ticks(robot, args.ticks)
                    load = os.getloadavg()[0]
                    print(
                        f"{delay:6.0f} | {plan.positions_per_tick} reads/tick, read {plan.read_s * 1e3:.2f} ms, slack {plan.slack_s * 1e3:.1f} ms".ljust(69)
                        + f" | {r['p50_ms']:6.2f}ms {r['p99_ms']:5.2f}ms | {r['position_hz_min']:5.1f} (mean {r['position_hz_mean']:4.0f})"
                        f" | {r['telemetry_hz_min']:12.1f} | {load:.2f}"
                    )
                    if delay == 0:
                        drv, bare = cycle_ratio(robot, args.cycles)
                        ratio_line = (
                            f"at 0 ms: driver read()+write() {drv:.0f} cycles/s, bare SDK loop {bare:.0f} cycles/s: ratio {drv / bare:.2f}"
                            f" (load avg {os.getloadavg()[0]:.2f})"
                        )
            except BusTooSlow as exc:
                print(f"{delay:6.0f} | refused: {exc}")
    print(ratio_line)


if __name__ == "__main__":
    main()
