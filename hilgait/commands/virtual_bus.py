"""``hilgait virtual-bus``: start the virtual AX-18 bus on a pty, driven by the twin, until Ctrl-C."""

from __future__ import annotations

import argparse
from pathlib import Path

from hilgait.commands import add_reality_flag
from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("virtual-bus", help="emulate the robot: its AX-18 bus and hub encoder on ptys, driven by the twin (print the ports; run until Ctrl-C)")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active", help="the stand-in robot's feet (default active)")
    p.add_argument("--faults", default="", help="e.g. drop=0.05,corrupt=0.01,heat=2:72,silent=10:2,voltage=11.1,seed=1")
    p.add_argument("--wire-time", action="store_true", help="delay replies by their wire time at the servos' baud")
    p.add_argument(
        "--usb-latency-ms", type=float, default=1.0, metavar="MS",
        help="delay every reply by MS more, as a USB adapter does (1-2 at a 1 ms latency timer, 16 at the FTDI default; default 1, as dry-run's; 0 = none)",
    )
    p.add_argument(
        "--link", type=Path, default=None, metavar="DIR",
        help="make DIR/servos and DIR/encoder links to the ptys and DIR/calibration.toml (see examples/virtual-rig.toml)",
    )
    add_reality_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.rehearsal import virtual_bus

    return virtual_bus(args.morphology, args.faults, args.wire_time, args.usb_latency_ms, args.link, args.reality)
