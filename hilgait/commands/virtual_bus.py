"""``hilgait virtual-bus``: start the virtual AX-18 bus on a pty, driven by the twin, until Ctrl-C."""

from __future__ import annotations

import argparse
import signal
import time

from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("virtual-bus", help="emulate the robot's AX-18 bus on a pty (print its port; run until Ctrl-C)")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active")
    p.add_argument("--faults", default="", help="e.g. drop=0.05,corrupt=0.01,heat=2:72,silent=10:2,voltage=11.1,seed=1")
    p.add_argument("--wire-time", action="store_true", help="delay replies by their wire time at the servos' baud")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.sim_twin.faults import parse_faults
    from hilgait.sim_twin.virtual_rig import start_rig

    faults = parse_faults(args.faults)

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)  # stop cleanly on SIGTERM too
    with start_rig(args.morphology, faults=faults, wire_time=args.wire_time) as rig:
        print(rig.port, flush=True)
        n = len(rig.truth().goal_ticks)
        print(f"virtual bus: {args.morphology}, {n} AX-18As; try `hilgait scan --port {rig.port} --ids 1-6`; Ctrl-C to stop", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0
