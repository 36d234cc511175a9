"""``hilgait scan --port PORT``: list the servos on a bus with their settings and health."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scan", help="list the Dynamixel servos on a bus (ID, model, firmware, baud, limits, heat, voltage)")
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=1_000_000, help="bus baud rate (default 1000000)")
    p.add_argument("--ids", default="0-253", help="ID range to ping, e.g. 1-6 (default 0-253)")
    p.set_defaults(func=run)


def parse_ids(text: str) -> range:
    from hilgait.errors import UserError

    lo, _, hi = text.partition("-")
    try:
        a, b = int(lo), int(hi or lo)
    except ValueError:
        raise UserError(f"--ids {text!r}: use FIRST-LAST, e.g. 1-6") from None
    if not (0 <= a <= 253 and 0 <= b <= 253):
        raise UserError(f"--ids {text!r}: IDs are 0..253")
    if a > b:
        raise UserError(f"--ids {text!r}: the first ID is after the last", f"write it low to high: --ids {b}-{a}")
    return range(a, b + 1)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.bus import scan

    return scan(args.port, args.baud, parse_ids(args.ids))
