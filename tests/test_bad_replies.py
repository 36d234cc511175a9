"""Every kind of bad reply against every driver call, on the in-process loopback (the real dynamixel-sdk, simulated time).

A malformed, short or foreign reply is a communication error to the driver, never a traceback (issue 21, item 1).
For each driver call a clean run records the requests it makes; then the reply to the first request of each shape
(instruction, address, size) is spoiled every way ``bad_replies.spoil`` knows: cut at every byte, a wrong length
byte, another servo's or no servo's ID, a bad checksum, an extra byte after it or before it, a stale reply of
another shape arriving first, a stale copy left behind. Spoiled once, the call gives the clean run's result (the
driver retried); spoiled on every try, a one-line ``BusError`` naming the servo (a "bus lost" trial, or the
session's one-line error) with torque off, or, where the reply itself still arrives whole and clean (a stray byte
before or after it, a stale copy after it), the clean result. Stale or garbled bytes waiting in the receive buffer
before each broadcast (goal sync write, torque on and off, the LED write of the bus measurement) change nothing.
Arbitrary bytes as replies give a value or a typed robot error, and a dry run session meets bad replies in torque_on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.clock import SimClock
from hilgait.morphology import morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.errors import BusError, ServoFault
from hilgait.robot.protocol1 import BROADCAST_ID, PING, READ, WRITE
from hilgait.robot.servo_bus import Bus, scan
from hilgait.sim_twin.bad_replies import KINDS, BadReply, spoil
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.loopback import LoopbackPort, Replies
from hilgait.sim_twin.virtual_bus import VirtualBus
from hilgait.trial.outcome import Invalid
from hilgait.trials.app.hardware import open_dry_run
from hilgait.trials.app.onrobot import run_rig_session, start_session
from hilgait.trials.session.config import parse_config

IDS = (1, 2, 3, 4, 5, 6)
ACTIVE = morphology("active")
HARMLESS = ("extra", "lead", "trail")  # the reply arrives whole and clean (a byte after or before it, a stale copy after it)
TARGET = np.array([0.1, 0.2, -0.1, -0.2, 0.15, -0.05])  # rad, inside every joint's limits


@dataclass
class Bench:
    robot: DynamixelRobot
    bus: VirtualBus
    port: LoopbackPort


def _bench() -> Bench:
    """Six virtual AX-18As whose present values all differ (a reply from the wrong servo or register shows)."""
    clock = SimClock()
    bus = VirtualBus(IDS, wire_time=True)
    k = np.arange(len(IDS))
    bus.set_present(position=500 + 7 * k, speed=3 + 11 * k, load=20 + 13 * k, temperature=30 + k)
    port = LoopbackPort(bus, clock)
    return Bench(DynamixelRobot(port, ACTIVE, clock=clock, latency_ms=1.0, read_speed_load=True), bus, port)


# -- the driver calls: (set up, call -> what the caller sees) ---------------------------------------------------
def _on(b: Bench) -> None:
    b.robot.torque_on()


def _torque_on(b: Bench) -> object:
    b.robot.torque_on()
    return b.bus.torque().tolist(), b.bus.goal_ticks().tolist()


def _read(b: Bench) -> object:
    s = b.robot.read()  # the first read after torque on reads every servo: position, speed, load
    return s.position, s.velocity, s.effort


def _write(b: Bench) -> object:
    b.robot.write(TARGET)  # a write with no read before it also reads one servo's health
    return b.bus.goal_ticks().tolist()


def _telemetry(b: Bench) -> object:
    tel = b.robot.telemetry()
    return tel.temperature_c, tel.voltage_v, tel.load_nm


def _measure(b: Bench) -> object:
    return dataclasses.astuple(b.robot.measure())


def _torque_off(b: Bench) -> object:
    b.robot.torque_off()
    return b.bus.torque().tolist()


def _open(b: Bench) -> None:
    b.robot.bus.open()


def _scan(b: Bench) -> object:
    return scan(b.robot.bus, range(0, 8))


CALLS: dict[str, tuple[Callable[[Bench], None] | None, Callable[[Bench], object]]] = {
    "torque_on": (None, _torque_on), "read": (_on, _read), "write": (_on, _write), "telemetry": (_on, _telemetry),
    "measure": (_on, _measure), "torque_off": (_on, _torque_off), "scan": (_open, _scan),
}


def _same(a: object, b: object) -> bool:
    """Equal, arrays with NaN where the other has NaN; floats of the bus measurement within 1e-12 s (the same sums, in another order)."""
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray | float) or isinstance(b, np.ndarray | float):
        return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0.0, atol=1e-12, equal_nan=True))
    return a == b


# -- tampering with the wire ----------------------------------------------------------------------------------------
class Recorder:
    """Passes every reply through; keeps (request, replies) in order."""

    def __init__(self) -> None:
        self.seen: list[tuple[bytes, list[bytes]]] = []

    def __call__(self, request: bytes, replies: Replies, now: float) -> Replies:
        self.seen.append((request, [raw for _, raw in replies]))
        return replies


class SpoilReply:
    """Spoils the reply to ``request``: its first occurrence only, or every one."""

    def __init__(self, request: bytes, kind: str, arg: int, every: bool) -> None:
        self.request, self.kind, self.arg, self.every = request, kind, arg, every
        self.hits = 0

    def __call__(self, request: bytes, replies: Replies, now: float) -> Replies:
        if request != self.request or (self.hits and not self.every):
            return replies
        self.hits += 1
        return [(due, spoil(raw, self.kind, self.arg)) for due, raw in replies]


class AfterBroadcast:
    """Bytes that arrive behind the first occurrence of ``request`` (a broadcast), waiting for the next transaction."""

    def __init__(self, request: bytes, raw: bytes, delay_s: float) -> None:
        self.request, self.raw, self.delay_s = request, raw, delay_s
        self.hits = 0

    def __call__(self, request: bytes, replies: Replies, now: float) -> Replies:
        if request != self.request or self.hits:
            return replies
        self.hits += 1
        return [*replies, (now + self.delay_s, self.raw)]


def _clean(call: str) -> tuple[object, list[tuple[bytes, list[bytes]]]]:
    setup, fn = CALLS[call]
    b = _bench()
    if setup is not None:
        setup(b)
    b.port.tamper = recorder = Recorder()
    return fn(b), recorder.seen


def _shape(request: bytes) -> tuple[int, bytes]:
    """Instruction and address (and size, for a READ): the requests that differ only in the servo are one shape."""
    return request[4], request[5:7] if request[4] == READ else request[5:6]


def _targets(seen: list[tuple[bytes, list[bytes]]]) -> list[tuple[bytes, bytes]]:
    """The first request of each shape that has a reply, with that reply."""
    out: dict[tuple[int, bytes], tuple[bytes, bytes]] = {}
    for request, replies in seen:
        if replies:
            out.setdefault(_shape(request), (request, replies[0]))
    return list(out.values())


def _args(kind: str, reply: bytes) -> list[int]:
    """Every ``arg`` of ``kind`` for this reply: cut at every byte, each wrong length byte, ..."""
    servo, length, params = reply[2], reply[3], len(reply) - 6
    if kind == "cut":
        return list(range(len(reply)))
    if kind == "length":
        return sorted({length - 1, length + 1, 0, 1, 0xFF} - {length})
    if kind == "id":
        return [IDS[IDS.index(servo) - 1], 9, BROADCAST_ID]  # another servo on the bus, a servo that is not there, broadcast
    if kind in ("extra", "lead"):
        return [0x00, 0xFF]
    if kind == "stale":
        return [0, params + 1] if params else [1, 2]  # a status of another shape than this one
    return [0]


def _run(call: str, tamper: Callable[[bytes, Replies, float], Replies]) -> tuple[str, object, Bench]:
    setup, fn = CALLS[call]
    b = _bench()
    if setup is not None:
        setup(b)
    b.port.tamper = tamper
    try:
        return "ok", fn(b), b
    except BusError as exc:  # what a session turns into a "bus lost" trial or its one-line error; anything else fails the test
        return "bus", exc, b


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("call", list(CALLS))
def test_a_bad_reply_once_is_retried_and_the_call_gives_the_clean_result(call: str, kind: str) -> None:
    clean, seen = _clean(call)
    targets = _targets(seen)
    assert targets
    for request, reply in targets:
        for arg in _args(kind, reply):
            what, got, _ = _run(call, SpoilReply(request, kind, arg, every=False))
            assert what == "ok" and _same(got, clean), f"{call}: reply {reply.hex(' ')} to {request.hex(' ')} spoiled {kind}={arg} once: {got}"


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("call", list(CALLS))
def test_a_bad_reply_every_time_is_a_one_line_bus_error_with_torque_off(call: str, kind: str) -> None:
    clean, seen = _clean(call)
    for request, reply in _targets(seen):
        servo = reply[2]
        for arg in _args(kind, reply):
            what, got, b = _run(call, SpoilReply(request, kind, arg, every=True))
            where = f"{call}: reply {reply.hex(' ')} to {request.hex(' ')} spoiled {kind}={arg} every time"
            if what == "bus":
                message = str(got)
                assert "\n" not in message and message.startswith("loopback:"), f"{where}: {message}"
                assert f"servo {servo}" in message or f"[{servo}]" in message or "torque off" in message, f"{where}: {message}"
                if call not in ("torque_on", "torque_off"):  # torque_on and torque_off switch off themselves; a session's exit path here
                    b.robot.__exit__(BusError, got, None)  # type: ignore[arg-type]
                assert not b.bus.torque().any(), f"{where}: torque left on"
            elif call == "scan" and not _same(got, clean):  # a servo that never answers cleanly is not listed; the others are
                assert [s.id for s in got] == [s.id for s in clean if s.id != servo], f"{where}: {got}"  # type: ignore[attr-defined]
            else:
                assert _same(got, clean), f"{where}: {got}"
            if call != "scan":  # the reply itself whole and clean behind a stray byte or before a stale copy: read; else never
                assert what == ("ok" if kind in HARMLESS else "bus"), f"{where}: {got}"


@pytest.mark.parametrize("call", [c for c in CALLS if c != "scan"])
def test_stale_or_garbled_bytes_waiting_before_a_broadcast_change_nothing(call: str) -> None:
    clean, seen = _clean(call)
    broadcasts = 0
    for k, (request, _) in enumerate(seen):
        if request[2] != BROADCAST_ID or any(r == request for r, _ in seen[:k]):
            continue
        after = next((replies[0] for _, replies in seen[k + 1 :] if replies), None)
        if after is None:
            continue
        broadcasts += 1
        stale = spoil(after, "trail")[len(after) :]  # the next reply's shape, from its servo, with other data: accepted if it were read
        for raw, delay_s in ((stale, 0.0), (b"\xff\xff" + after[2:3], 0.0), (b"\xff\xff" + after[2:3], 20e-6), (b"\x00\xff", 20e-6)):
            what, got, _ = _run(call, AfterBroadcast(request, raw, delay_s))
            assert what == "ok" and _same(got, clean), f"{call}: {raw.hex(' ')} {delay_s * 1e6:.0f} us after {request.hex(' ')}: {got}"
    assert broadcasts or call in ("read", "telemetry"), f"{call} sent no broadcast followed by a read"


@pytest.mark.parametrize("call", list(CALLS))
def test_stale_bytes_waiting_in_the_receive_buffer_before_a_call_change_nothing(call: str) -> None:
    clean, seen = _clean(call)
    first = next(replies[0] for _, replies in seen if replies)
    for raw in (spoil(first, "trail")[len(first) :], b"\xff\xff" + first[2:3], b"\xff"):
        setup, fn = CALLS[call]
        b = _bench()
        if setup is not None:
            setup(b)
        b.port.feed(raw)
        assert _same(fn(b), clean), f"{call}: {raw.hex(' ')} waiting before it"


# -- any bytes at all ---------------------------------------------------------------------------------------------------
_WIRE = st.lists(st.one_of(st.sampled_from([0xFF, 0x00, 0x01, 0x02, 0x04, 0x06, 0xFE]), st.integers(0, 255)), max_size=24).map(bytes)
_REQUESTS = st.sampled_from([(PING, [], 0), (READ, [36, 2], 2), (READ, [36, 8], 8), (READ, [0, 2], 2), (WRITE, [30, 0, 2], 0)])


def _loopback_with(replies: list[bytes]) -> LoopbackPort:
    """A port whose every request is answered by the next of ``replies`` (arriving 100 us later), whatever was asked."""
    clock = SimClock()
    port = LoopbackPort(VirtualBus(IDS, wire_time=True), clock)
    queue = list(replies)
    port.tamper = lambda request, got, now: [(now + 1e-4, queue.pop(0))] if queue and request[2] != BROADCAST_ID else []
    port.openPort()
    return port


@settings(max_examples=400, deadline=None)
@given(request=_REQUESTS, wire=_WIRE)
def test_the_sdks_reply_parsing_raises_nothing_on_any_bytes(request: tuple[int, list[int], int], wire: bytes) -> None:
    """What ``_MALFORMED_REPLY``'s comment rests on: ``txRxPacket`` (``rxPacket``) returns a result for any bytes, never raises."""
    instruction, params, _ = request
    port = _loopback_with([wire])
    packet = [0, 0, 1, len(params) + 2, instruction, *params, 0]
    _, result, _ = PacketHandler(1.0).txRxPacket(port, packet)
    assert result in (COMM_SUCCESS, COMM_RX_CORRUPT, COMM_RX_TIMEOUT)


@settings(max_examples=400, deadline=None)
@given(request=_REQUESTS, wires=st.lists(_WIRE, min_size=1, max_size=4))
def test_any_bytes_as_replies_give_a_value_or_a_typed_robot_error(request: tuple[int, list[int], int], wires: list[bytes]) -> None:
    """The Bus on arbitrary replies (one per try): the value, ``BusError`` or ``ServoFault``, nothing else; never data of the wrong size."""
    instruction, params, size = request
    bus = Bus(_loopback_with(wires), retries=3)
    bus.open()
    try:
        if instruction == PING:
            model = bus.ping(1)
            assert model is None or 0 <= model <= 0xFFFF
        elif instruction == READ:
            assert len(bus.read_bytes(1, params[0], size)) == size
        else:
            bus.write(1, params[0], 2, int.from_bytes(bytes(params[1:]), "little"))
    except (BusError, ServoFault) as exc:
        assert "\n" not in str(exc)


# -- a session that meets them --------------------------------------------------------------------------------------------
@pytest.mark.slow  # a whole session (simulated time, ~4-10 s of CPU)
def test_a_dry_run_session_whose_first_torque_on_meets_bad_replies_records_one_bus_lost_trial_and_goes_on(tmp_path: Path) -> None:
    """On simulated time: the first four model-number reads of servo 1 meet a late PING status (the SDK's ping raised
    IndexError on it, issue 21): verify gives up on servo 1, that trial is "bus lost", re-run, and the session ends."""
    cfg = parse_config({
        "rig": {"robot": "dynamixel", "morphology": "active", "port": "virtual"},
        "session": {"optimizer": "random", "pop": 2, "gens": 1, "periods": 2, "warmup_periods": 1, "move_s": 0.5, "reference_every": 0, "rewalk": 0},
    })
    journal = start_session(tmp_path / "s", cfg)
    with open_dry_run("active", camera=False) as rig:
        assert isinstance(rig.handle, SimRig)
        rig.handle.core.bus.spoiler.add(BadReply("stale", 0, READ, servo_id=1, address=0, times=4))  # verify pings 4 times
        run_rig_session(journal, rig, cfg, live=False)
        assert rig.handle.core.bus.spoiler.spoiled == 4
        assert not any(rig.handle.truth().torque)
    rows = journal.trial_rows()
    invalid = [r for r in rows if not r["valid"]]
    assert len(invalid) == 1 and invalid[0]["invalid"] == Invalid.BUS_LOST and "no answer from [1]" in invalid[0]["reason"], invalid
    assert journal.count_trials() == (2, 1)


def test_the_loopback_reads_nothing_for_a_count_of_zero_or_less_as_pyserial_does() -> None:
    """The SDK's rxPacket asks for ``wait_length - rx_length`` bytes, negative after a length byte of 0 or 1."""
    port = _loopback_with([])
    port.feed(b"\xff\xff\x01\x00\x00\x00")
    assert port.readPort(-2) == b"" and port.readPort(0) == b""
    assert port.getBytesAvailable() == 6
