"""``hilgait play``: walk one gait on the twin or on the robot and print its result.

On the robot (``--robot dynamixel --port PORT``) the gait runs through the same
trial loop as on the twin. There is no hub sensor in this path yet, so distance
and fitness are reported as unmeasured; what is measured is joint tracking
(RMS and worst |measured - commanded| one tick later) and servo health.
"""

from __future__ import annotations

import argparse

from hilgait.commands import add_twin_flag
from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="walk one gait and print distance, speed and fitness")
    p.add_argument("--robot", choices=["twin", "dynamixel"], default="twin", help="where to walk (default: the PyBullet twin)")
    p.add_argument("--port", help="serial port of the servo bus (with --robot dynamixel), e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=1_000_000, help="bus baud rate (default 1000000)")
    p.add_argument("--joint-map", help="joint map JSON (default: IDs 1..6 = left hip/knee/ankle, right hip/knee/ankle)")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active", help="the robot's feet (default active)")
    p.add_argument("--genome", help="comma-separated genes in [0, 1] (default: a hand-made gait)")
    p.add_argument("--periods", type=int, default=12, help="scored gait periods (default 12)")
    p.add_argument("--warmup", type=int, default=2, help="unscored warm-up periods (default 2)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's window to watch the twin")
    add_twin_flag(p, "the twin to walk on (--robot twin)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.play import play

    return play(args.morphology, args.genome, args.periods, args.warmup, args.robot, args.port, args.baud, args.joint_map, args.gui, args.twin)
