"""Bus cycle benchmark: DynamixelRobot through dynamixel-sdk against the virtual bus
with wire-time emulation at 1 Mbps, return delay 0, 6 servos.

1. Back-to-back cycles (one SYNC_WRITE of 6 goals + 6 position reads, no
   telemetry): achieved rate vs the wire limit (26 B + 6 x 16 B at 10 us/B =
   1.22 ms, ~820 Hz).
2. A 100 Hz control tick (write + reads + one servo's telemetry, WallClock
   sleep): p50/p99 of |actual tick start - scheduled|.

Usage: python benchmarks/bus_cycle.py [--cycles 3000] [--ticks 1000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hilgait.morphology import morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.sim_twin.virtual_rig import start_rig

WIRE_LIMIT_S = (26 + 6 * 16) * 10e-6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--ticks", type=int, default=1000)
    args = ap.parse_args()
    morph = morphology("active")
    with start_rig("active", wire_time=True) as rig:
        robot = DynamixelRobot(rig.port, morph, retries=10, margin_ms=5.0)  # a loaded shared host can stall the rig for ms
        with robot:
            q = robot.read().position
            ids = robot.joint_map.ids
            goals = robot.goal_ticks(q)
            durations = []
            for _ in range(args.cycles):
                t = time.perf_counter()
                robot.bus.sync_write(30, 2, dict(zip(ids, (int(g) for g in goals))))
                for i in ids:
                    robot.bus.read(i, 36, 2)
                durations.append(time.perf_counter() - t)
            d = np.array(durations)
            rate = 1.0 / d.mean()
            print(f"cycle (write + 6 reads): mean {d.mean() * 1e3:.3f} ms, p50 {np.median(d) * 1e3:.3f} ms, p99 {np.percentile(d, 99) * 1e3:.3f} ms")
            print(f"rate {rate:.0f} Hz = {rate * WIRE_LIMIT_S * 100:.0f}% of the {1 / WIRE_LIMIT_S:.0f} Hz wire limit (target >= 75%)")
            clock, late = robot.clock, []
            t0 = clock.now() + 0.01
            for k in range(args.ticks):
                due = t0 + k * 0.01
                clock.sleep_until(due)
                late.append(clock.now() - due)
                robot.read()
                robot.write(q)
            j = np.abs(np.array(late)) * 1e6
            print(f"100 Hz tick jitter over {args.ticks} ticks: p50 {np.median(j):.0f} us, p99 {np.percentile(j, 99):.0f} us, max {j.max():.0f} us")
            print(f"bus stats: {rig.truth().stats}")


if __name__ == "__main__":
    main()
