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
    if not 0 <= a <= b <= 253:
        raise UserError(f"--ids {text!r}: IDs are 0..253")
    return range(a, b + 1)


def run(args: argparse.Namespace) -> int:
    from hilgait.commands import check_baud
    from hilgait.errors import UserError
    from hilgait.robot.dynamixel import Bus, scan
    from hilgait.robot.faults import RobotError

    ids = parse_ids(args.ids)
    check_baud(args.baud)
    bus = Bus(args.port, args.baud, latency_ms=16.0)  # until doctor says otherwise, assume a slow adapter
    try:
        bus.open()
        found = scan(bus, ids)
    except RobotError as exc:
        raise UserError(str(exc)) from None
    finally:
        bus.close()
    if not found:
        raise UserError(f"no servo answered on {args.port} at {args.baud} baud (IDs {args.ids}): check power, cabling and baud")
    print(f"{'id':>3} {'model':>5} {'fw':>3} {'baud':>8} {'delay':>6} {'cw':>5} {'ccw':>5} {'temp':>5} {'volt':>5} torque")
    for s in found:
        print(f"{s.id:3d} {s.model:5d} {s.firmware:3d} {s.baud:8.0f} {s.return_delay_us:4d}us {s.cw_limit:5d} {s.ccw_limit:5d} {s.temperature_c:4.0f}C {s.voltage_v:4.1f}V {'on' if s.torque_enabled else 'off'}")
    return 0
