"""``hilgait doctor --port PORT``: check the bus setup for a fast, safe run and print each fix."""

from __future__ import annotations

import argparse

from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check return delay, latency timer, limits, voltage and temperatures; print the fixes")
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=1_000_000)
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active")
    p.add_argument("--joint-map", help="joint map JSON (default: the morphology's default map)")
    p.set_defaults(func=run)


def diagnose(port: str, baud: int, morph_name: str, joint_map: str | None) -> list[str]:
    """One line per problem found, each with its fix; empty when all is well."""
    from hilgait.morphology import morphology
    from hilgait.robot.dynamixel import Bus, scan
    from hilgait.robot.jointmap import default_joint_map, load_joint_map
    from hilgait.robot.latency import latency_advice
    from hilgait.robot.safety import SafetyPolicy

    morph = morphology(morph_name)
    jmap = load_joint_map(joint_map) if joint_map else default_joint_map(morph)
    jmap.check_for(morph)
    policy = SafetyPolicy()
    problems = []
    advice = latency_advice(port)
    if advice:
        problems.append(advice)
    bus = Bus(port, baud, latency_ms=16.0)
    bus.open()
    try:
        found = {s.id: s for s in scan(bus, range(0, 254 if len(jmap.ids) == 0 else max(jmap.ids) + 8))}
    finally:
        bus.close()
    cw, ccw = jmap.tick_limits
    for k, (name, i) in enumerate(zip(jmap.names, jmap.ids)):
        s = found.get(i)
        if s is None:
            problems.append(f"servo {i} ({name}): no answer; check its cable and ID (hilgait scan --port {port})")
            continue
        if s.model != 18:
            problems.append(f"servo {i} ({name}): model {s.model}, expected an AX-18A (18)")
        if s.return_delay_us:
            problems.append(f"servo {i} ({name}): return delay {s.return_delay_us} us; the driver sets it to 0 on start (4.2 -> 1.2 ms per bus cycle)")
        if (s.cw_limit, s.ccw_limit) != (cw[k], ccw[k]):
            problems.append(f"servo {i} ({name}): angle limits {s.cw_limit}..{s.ccw_limit} ticks, joint map says {cw[k]}..{ccw[k]}; the driver writes them on start")
        if s.temperature_c > policy.start_max_c:
            problems.append(f"servo {i} ({name}): {s.temperature_c:.0f} C, above {policy.start_max_c:.0f} C: let it cool to {policy.cool_c:.0f} C")
        lo, hi = policy.start_volts
        if not lo <= s.voltage_v <= hi:
            problems.append(f"servo {i} ({name}): supply {s.voltage_v:.1f} V outside {lo}-{hi} V: charge or replace the battery")
    for i in sorted(set(found) - set(jmap.ids)):
        problems.append(f"servo {i}: on the bus but not in the joint map; remove it or add it to the map")
    return problems


def run(args: argparse.Namespace) -> int:
    from hilgait.commands import check_baud
    from hilgait.errors import UserError
    from hilgait.robot.faults import RobotError

    check_baud(args.baud)
    try:
        problems = diagnose(args.port, args.baud, args.morphology, args.joint_map)
    except RobotError as exc:
        raise UserError(str(exc)) from None
    for line in problems:
        print(f"- {line}")
    if not problems:
        print(f"{args.port}: all checks passed")
    return 1 if problems else 0
