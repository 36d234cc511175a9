"""``hilgait doctor`` and ``hilgait scan``: check a servo bus for a fast, safe session, and list what is on it.

Doctor says for each finding whether the user must fix it.

What the driver sets itself on start (return delay 0, the joint map's angle
limits) is reported as a note, not a problem: a factory-fresh bus passes.
What only the user can fix (the adapter's latency timer, a missing or wrong
servo, heat, the battery, a bus too slow for the gait's tick) is a problem.
The bus is measured too: the round trip of one READ and of one SYNC_WRITE,
and the read plan a 100 Hz gait would get (``hilgait.robot.readplan``).
"""

from __future__ import annotations

from dataclasses import dataclass

from hilgait.errors import UserError
from hilgait.morphology import morphology
from hilgait.robot.errors import RobotError
from hilgait.robot.jointmap import JointMap, default_joint_map, load_joint_map
from hilgait.robot.latency import latency_advice
from hilgait.robot.readplan import BusTooSlow, plan_reads
from hilgait.robot.safety import SafetyPolicy
from hilgait.robot.servo_bus import Bus, measure_bus, scan

TICK_S = 0.01  # the gait's control tick


@dataclass(frozen=True)
class Finding:
    text: str
    must_fix: bool  # False: the driver takes care of it on start


def diagnose(port: str, baud: int, morph_name: str, joint_map: str | None) -> tuple[list[Finding], str]:
    """Every finding (problem or note) and the measured read plan's description."""
    morph = morphology(morph_name)
    jmap: JointMap = load_joint_map(joint_map) if joint_map else default_joint_map(morph)
    jmap.check_for(morph)
    policy = SafetyPolicy()
    findings: list[Finding] = []
    advice = latency_advice(port)
    if advice:
        findings.append(Finding(advice, must_fix=True))
    bus = Bus(port, baud, latency_ms=16.0)  # patient enough for an adapter at the FTDI default
    bus.open()
    plan = ""
    try:
        found = {s.id: s for s in scan(bus, range(0, 254 if len(jmap.ids) == 0 else max(jmap.ids) + 8))}
        present = [i for i in jmap.ids if i in found]
        if present:
            timing = measure_bus(bus, present)
            try:
                plan = plan_reads(timing, len(jmap.ids), TICK_S).describe(policy.stall_s)
            except BusTooSlow as exc:
                findings.append(Finding(str(exc), must_fix=True))
            plan = (
                f"bus: a read takes {timing.read_s * 1e3:.2f} ms, a goal write {timing.write_s * 1e3:.2f} ms "
                f"(reply timeout {max(2.0 * timing.read_s * 1e3, 2.5):.1f} ms + margin)" + (f"; plan: {plan}" if plan else "")
            )
    finally:
        bus.close()
    cw, ccw = jmap.tick_limits
    for k, (name, i) in enumerate(zip(jmap.names, jmap.ids)):
        s = found.get(i)
        if s is None:
            findings.append(Finding(f"servo {i} ({name}): no answer; check its cable and ID (hilgait scan --port {port})", True))
            continue
        if s.model != 18:
            findings.append(Finding(f"servo {i} ({name}): model {s.model}, expected an AX-18A (18)", True))
        if s.return_delay_us:
            note = f"servo {i} ({name}): return delay {s.return_delay_us} us; the driver sets it to 0 on start (4.2 -> 1.2 ms per bus cycle)"
            findings.append(Finding(note, False))
        if (s.cw_limit, s.ccw_limit) != (cw[k], ccw[k]):
            note = f"servo {i} ({name}): angle limits {s.cw_limit}..{s.ccw_limit} ticks, joint map says {cw[k]}..{ccw[k]}; the driver writes them on start"
            findings.append(Finding(note, False))
        if s.temperature_c > policy.start_max_c:
            hot = f"servo {i} ({name}): {s.temperature_c:.0f} C, above {policy.start_max_c:.0f} C: let it cool to {policy.cool_c:.0f} C"
            findings.append(Finding(hot, True))
        lo, hi = policy.start_volts
        if not lo <= s.voltage_v <= hi:
            findings.append(Finding(f"servo {i} ({name}): supply {s.voltage_v:.1f} V outside {lo}-{hi} V: charge or replace the battery", True))
    for i in sorted(set(found) - set(jmap.ids)):
        findings.append(Finding(f"servo {i}: on the bus but not in the joint map; remove it or add it to the map", True))
    return findings, plan


def doctor(port: str, baud: int, morph_name: str, joint_map: str | None) -> int:
    """Print the findings (problems first, then notes) and the bus plan; exit status 1 only when the user must fix something."""
    findings, plan = diagnose(port, baud, morph_name, joint_map)
    problems = [f for f in findings if f.must_fix]
    for f in problems:
        print(f"- fix: {f.text}")
    for f in findings:
        if not f.must_fix:
            print(f"- note (set on start, nothing to do): {f.text}")
    if plan:
        print(plan)
    print(f"{port}: {len(problems)} problem(s) to fix" if problems else f"{port}: ready (nothing to fix)")
    return 1 if problems else 0


def scan_bus(port: str, baud: int, ids: range) -> int:
    """``hilgait scan``: ping ``ids`` and print each servo's model, firmware, baud, return delay, limits, heat and voltage."""
    bus = Bus(port, baud, latency_ms=16.0)  # until doctor says otherwise, assume a slow adapter
    try:
        bus.open()
        found = scan(bus, ids)
    except RobotError as exc:
        raise UserError(str(exc)) from None
    finally:
        bus.close()
    if not found:
        raise UserError(f"no servo answered on {port} at {baud} baud (IDs {ids.start}-{ids.stop - 1})", "check power, cabling and baud")
    print(f"{'id':>3} {'model':>5} {'fw':>3} {'baud':>8} {'delay':>6} {'cw':>5} {'ccw':>5} {'temp':>5} {'volt':>5} torque")
    for s in found:
        print(
            f"{s.id:3d} {s.model:5d} {s.firmware:3d} {s.baud:8.0f} {s.return_delay_us:4d}us {s.cw_limit:5d} {s.ccw_limit:5d}"
            f" {s.temperature_c:4.0f}C {s.voltage_v:4.1f}V {'on' if s.torque_enabled else 'off'}"
        )
    return 0
