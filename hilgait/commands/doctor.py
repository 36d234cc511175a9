"""``hilgait doctor --port PORT``: check the bus setup for a fast, safe run and print each fix."""

from __future__ import annotations

import argparse

from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "doctor", help="check the latency timer, servos, limits, voltage, heat and bus speed; print what to fix (exit 1) and what the driver sets itself",
    )
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=1_000_000, help="bus baud rate (default 1000000)")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active", help="which servos to expect: the robot's feet (default active)")
    p.add_argument("--joint-map", help="joint map JSON (default: the morphology's default map)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.bus import doctor

    return doctor(args.port, args.baud, args.morphology, args.joint_map)
