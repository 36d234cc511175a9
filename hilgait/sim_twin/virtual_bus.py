"""A byte-exact Protocol 1.0 bus of N virtual AX-18As, with no I/O of its own.

``VirtualBus.receive(data, now)`` takes the bytes a host wrote and returns the
status packets to send back, each with the wall time it is due. The servos keep
the full AX-18A control table (EEPROM and RAM, factory defaults), honour the
status return level and return delay, and set the error bits a real servo sets:
checksum, instruction (unknown code, ACTION without REG_WRITE), range (read-only
or reserved address, value too large), angle limit (goal outside CW/CCW; the
goal is clamped), overheating and input voltage (from the present values). A
servo above its temperature limit with the overheat bit in its shutdown mask
turns its torque off, as the AX does.

Physics is not here: the rig (``pty_rig``) reads ``goal_ticks``/``torque``
and feeds back present position, speed, load, voltage and the temperature of
``thermal_step``. Wire time: with ``wire_time=True`` a reply is due when its
last byte would have arrived at the configured baud (10 bits per byte), after
the instruction's own bytes and the return delay, on one half-duplex bus.
USB time: every reply is due ``faults.usb_latency_ms`` later still (a USB
adapter holds a short reply until its latency timer or the next frame; the
wire itself is not held). Faults (``hilgait.sim_twin.faults.Faults``): drop or corrupt a fraction of replies, heat one servo,
go silent ("unplugged": nothing heard, nothing said) for a while. ``spoiler``: bad replies
delivered on purpose (``hilgait.sim_twin.bad_replies``: cut, wrong length byte, wrong ID, ...).
"""

from __future__ import annotations

import functools
import random
import struct
from dataclasses import dataclass, field

import numpy as np

from hilgait.morphology import AX18_STALL_TORQUE_NM
from hilgait.robot.ax18 import CONTROL_TABLE, REG, TABLE_SIZE, baud_from_register
from hilgait.robot.errors import ErrorBits
from hilgait.robot.protocol1 import (
    ACTION,
    BROADCAST_ID,
    PING,
    READ,
    REG_WRITE,
    RESET,
    SYNC_WRITE,
    WRITE,
    Packet,
    PacketParser,
    encode,
)
from hilgait.sim_twin.bad_replies import Spoiler
from hilgait.sim_twin.faults import Faults

AMBIENT_C = 25.0
THERMAL_RISE_AT_STALL_K = 110.0  # steady-state rise holding stall torque (AX-18A: ~1.8 N m)
THERMAL_TIME_CONSTANT_S = 150.0


def thermal_step(temp_c: np.ndarray, torque_nm: np.ndarray, dt: float, enabled: np.ndarray | None = None) -> np.ndarray:
    """First-order heating by copper loss: dT/dt = (T_amb + K (tau/tau_stall)^2 - T) / tau_th.

    ``enabled`` (per servo, default all): a servo with torque off draws no
    current, so tau = 0 there and it only cools, whatever torque is reported.
    It runs every physics step on six numbers: scalar arithmetic, the array form's operations in its order (the same
    numbers to the bit, ``tests/test_dry_run_speed_paths.py``), a quarter of the array calls' time.
    """
    decay = float(1.0 - np.exp(-dt / THERMAL_TIME_CONSTANT_S))
    temps, torques = np.asarray(temp_c, dtype=float).tolist(), np.asarray(torque_nm, dtype=float).tolist()
    on = [True] * len(temps) if enabled is None else np.asarray(enabled, dtype=bool).tolist()
    out = []
    for t, tau, e in zip(temps, torques, on):
        u = (tau if e else 0.0) / AX18_STALL_TORQUE_NM
        out.append(t + (AMBIENT_C + THERMAL_RISE_AT_STALL_K * (u * u) - t) * decay)  # (tau / tau_stall) ** 2 is u * u in numpy too
    return np.array(out)


_DEFAULTS = bytearray(TABLE_SIZE)
for _r in CONTROL_TABLE:
    _DEFAULTS[_r.address : _r.address + _r.size] = _r.default.to_bytes(_r.size, "little")
_OWNER: dict[int, tuple] = {}  # address -> (register, byte index)
for _r in CONTROL_TABLE:
    for _k in range(_r.size):
        _OWNER[_r.address + _k] = (_r, _k)


_TEMP, _TEMP_LIMIT, _VOLT, _V_MIN, _V_MAX, _SHUTDOWN = (
    REG[n].address for n in ("present_temperature", "temperature_limit", "present_voltage", "min_voltage_limit", "max_voltage_limit", "shutdown")
)
# One-byte registers read on every packet, and the registers a write checks, by address: the hot paths skip the name lookup.
_ID, _BAUD, _RETURN_DELAY, _STATUS_LEVEL, _TORQUE_ENABLE, _LOCK = (
    REG[n].address for n in ("id", "baud_rate", "return_delay_time", "status_return_level", "torque_enable", "lock")
)
_GOAL_REG, _TORQUE_REG = REG["goal_position"], REG["torque_enable"]
_GOAL = _GOAL_REG.address
assert _GOAL_REG.size == 2 and _GOAL_REG.writable and not _GOAL_REG.eeprom  # what VirtualServo._write_goal takes for granted
_PRESENT = struct.Struct("<HHH")  # present position, speed, load: three 2-byte registers from address 36


@functools.cache
def _touched(address: int, end: int) -> frozenset | None:
    """The registers a write of bytes ``address .. end - 1`` touches; None if any byte is no register's."""
    if any(a not in _OWNER for a in range(address, end)):
        return None
    return frozenset(_OWNER[a][0] for a in range(address, end))


class VirtualServo:
    """One AX-18A's control table and instruction semantics."""

    def __init__(self, servo_id: int) -> None:
        self.table = bytearray(_DEFAULTS)
        self.table[REG["id"].address] = servo_id
        self.pending: tuple[int, bytes] | None = None
        self.latched = 0  # error bits from broadcast writes, reported with the next status

    def get(self, name: str) -> int:
        r = REG[name]
        return int.from_bytes(self.table[r.address : r.address + r.size], "little")

    def set(self, name: str, value: int) -> None:
        r = REG[name]
        self.table[r.address : r.address + r.size] = int(value).to_bytes(r.size, "little")

    @property
    def id(self) -> int:
        return self.table[_ID]

    def state_bits(self) -> int:
        t = self.table  # one-byte registers, read directly: this runs for every reply and every physics step
        bits = 0
        if t[_TEMP] > t[_TEMP_LIMIT]:
            bits |= ErrorBits.OVERHEATING
        if not t[_V_MIN] <= t[_VOLT] <= t[_V_MAX]:
            bits |= ErrorBits.INPUT_VOLTAGE
        return bits

    def shutdown_active(self) -> bool:
        return bool(self.state_bits() & self.table[_SHUTDOWN])

    def write(self, address: int, data: bytes) -> int:
        """Apply a WRITE; returns error bits (range: nothing written; angle limit: goal clamped)."""
        if address == _GOAL and len(data) == 2:
            return self._write_goal(data[0] | data[1] << 8)
        end = address + len(data)
        if not data or end > TABLE_SIZE:
            return ErrorBits.RANGE
        touched = _touched(address, end)
        if touched is None:
            return ErrorBits.RANGE
        new = bytearray(self.table)
        new[address:end] = data
        for r in touched:
            value = int.from_bytes(new[r.address : r.address + r.size], "little")
            if not r.writable or value > r.high or (r.eeprom and self.table[_LOCK]):
                return ErrorBits.RANGE
        bits = 0
        if _GOAL_REG in touched:
            cw, ccw = (int.from_bytes(new[a : a + 2], "little") for a in (6, 8))
            value = int.from_bytes(new[30:32], "little")
            if (cw or ccw) and not cw <= value <= ccw:
                bits |= ErrorBits.ANGLE_LIMIT
                new[30:32] = min(max(value, cw), ccw).to_bytes(2, "little")
        if _TORQUE_REG in touched and new[24] and self.shutdown_active():
            new[24] = 0  # a shut-down servo refuses torque until the cause is gone
        self.table[:] = new
        return bits

    def _write_goal(self, value: int) -> int:
        """A write of the goal position alone (every control tick): the checks ``write`` makes for this one RAM register."""
        if value > _GOAL_REG.high:
            return ErrorBits.RANGE
        t = self.table
        cw, ccw = t[6] | t[7] << 8, t[8] | t[9] << 8
        bits = 0
        if (cw or ccw) and not cw <= value <= ccw:
            bits = ErrorBits.ANGLE_LIMIT
            value = min(max(value, cw), ccw)
        t[_GOAL], t[_GOAL + 1] = value & 0xFF, value >> 8
        return bits


@dataclass
class Silence:
    """The bus is unplugged for ``start <= now < until`` (wall seconds)."""

    start: float = 0.0
    until: float = -1.0


@dataclass
class VirtualBus:
    """N servos on one half-duplex bus; ``receive`` returns ``[(due_time, reply_bytes)]``."""

    ids: tuple[int, ...]
    faults: Faults = Faults()
    wire_time: bool = False
    servos: list[VirtualServo] = field(init=False)
    log: list[tuple[int, int]] = field(init=False, default_factory=list)  # (servo index, goal ticks) of every goal write

    def __post_init__(self) -> None:
        self.servos = [VirtualServo(i) for i in self.ids]
        self._parser = PacketParser()
        self._rng = random.Random(self.faults.seed)
        self._free_at = 0.0  # wire time: when the bus is next idle
        self._baud = (-1, 0.0)  # (baud register, s per byte) last computed
        self.silence = Silence()
        self.spoiler = Spoiler()
        self.stats = {"packets": 0, "replies": 0, "dropped": 0, "corrupted": 0, "checksum_errors": 0}
        self.changes = 0  # packets that may have changed a register (anything but READ and PING): the physics side re-reads only then
        if self.faults.heat is not None:
            i, c = self.faults.heat
            self.servos[i].set("present_temperature", round(c))
        for s in self.servos:
            s.set("present_voltage", round(self.faults.voltage * 10))

    # -- physics side ----------------------------------------------------------
    def goal_ticks(self) -> np.ndarray:
        return np.array([s.table[30] | s.table[31] << 8 for s in self.servos])  # goal position, 2 bytes little-endian

    def torque(self) -> np.ndarray:
        return np.array([bool(s.table[_TORQUE_ENABLE]) for s in self.servos])

    def torque_limit(self) -> np.ndarray:
        """Fraction of stall torque each servo may use (min of max torque and torque limit)."""
        return np.array([min(s.get("torque_limit"), s.get("max_torque")) / 1023.0 for s in self.servos])

    def set_present(
        self, position: np.ndarray | list[int], speed: np.ndarray | list[int], load: np.ndarray | list[int], temperature: np.ndarray,
    ) -> bool:
        """Feed physics back (raw register values, one per servo); enforce the overheat shutdown (True if it turned a servo's torque off).
        Called at 240 Hz: the table is written directly."""
        shut = False
        values = (np.asarray(a).tolist() if not isinstance(a, list) else a for a in (position, speed, load, temperature))
        for s, p, v, f, t in zip(self.servos, *values):
            tb = s.table
            p = int(p)
            _PRESENT.pack_into(tb, 36, p, int(v), int(f))  # position, speed, load
            tb[43] = min(max(round(t), 0), 255)  # present temperature
            margin = max(tb[26], 1)  # CW compliance margin
            tb[46] = int(abs(tb[30] + 256 * tb[31] - p) > margin)  # moving: |goal - present| beyond the margin
            if tb[24] and s.shutdown_active():
                tb[24] = 0  # torque enable
                tb[25] = 1  # LED
                shut = True
        return shut

    # -- wire side ---------------------------------------------------------------
    def byte_time(self) -> float:
        """s per byte at the baud register's rate (kept for the register's value: this runs for every packet and reply)."""
        register = self.servos[0].table[_BAUD]
        if register != self._baud[0]:
            self._baud = (register, 10.0 / baud_from_register(register))
        return self._baud[1]

    def receive(self, data: bytes, now: float) -> list[tuple[float, bytes]]:
        if self.silence.start <= now < self.silence.until:
            return []
        out: list[tuple[float, bytes]] = []
        for packet in self._parser.feed(data):
            self.stats["packets"] += 1
            self.changes += packet.code not in (READ, PING)
            size = len(packet.params) + 6
            end = max(now, self._free_at) + size * self.byte_time() if self.wire_time else now
            self._free_at = end
            reply = self._handle(packet)
            if reply is None:
                continue
            servo, raw = reply
            if self.wire_time:
                end += 2e-6 * servo.table[_RETURN_DELAY] + len(raw) * self.byte_time()
                self._free_at = end
            r = self._rng.random()
            if r < self.faults.drop:
                self.stats["dropped"] += 1
                continue
            if r < self.faults.drop + self.faults.corrupt:
                self.stats["corrupted"] += 1
                k = self._rng.randrange(2, len(raw))
                raw = raw[:k] + bytes((raw[k] ^ 0x5A,)) + raw[k + 1 :]
            raw = self.spoiler.apply(packet, raw)
            self.stats["replies"] += 1
            out.append((end + 1e-3 * self.faults.usb_latency_ms, raw))
        return out

    def _find(self, servo_id: int) -> VirtualServo | None:
        for s in self.servos:
            if s.table[_ID] == servo_id:
                return s
        return None

    def _status(self, s: VirtualServo, code: int, bits: int, params: bytes = b"", level: int | None = None) -> tuple[VirtualServo, bytes] | None:
        level = s.table[_STATUS_LEVEL] if level is None else level
        if not (code == PING or (code == READ and level >= 1) or level >= 2):
            s.latched |= bits & ~ErrorBits.CHECKSUM
            return None
        bits |= s.state_bits() | s.latched
        s.latched = 0
        return s, encode(s.id, bits & 0x7F, params)

    def _handle(self, p: Packet) -> tuple[VirtualServo, bytes] | None:
        targets = self.servos if p.id == BROADCAST_ID else [s for s in [self._find(p.id)] if s]
        if not targets:
            return None
        if not p.checksum_ok:
            self.stats["checksum_errors"] += 1
            return None if p.id == BROADCAST_ID else self._status(targets[0], WRITE, ErrorBits.CHECKSUM)
        if p.code == SYNC_WRITE:
            if len(p.params) < 2 or p.params[1] == 0 or (len(p.params) - 2) % (p.params[1] + 1):
                return None
            address, size = p.params[0], p.params[1]
            for k in range(2, len(p.params), size + 1):
                s = self._find(p.params[k])
                if s is not None:
                    s.latched |= s.write(address, p.params[k + 1 : k + 1 + size])
                    self._log(s, address, size)
            return None
        replies = []
        for s in targets:
            replies.append(self._execute(s, p))
        return replies[0] if p.id != BROADCAST_ID else None

    def _log(self, s: VirtualServo, address: int, size: int) -> None:
        if address <= _GOAL < address + size:
            self.log.append((self.servos.index(s), s.table[_GOAL] | s.table[_GOAL + 1] << 8))

    def _execute(self, s: VirtualServo, p: Packet) -> tuple[VirtualServo, bytes] | None:
        code, params = p.code, p.params
        if code == PING:
            return self._status(s, PING, 0)
        if code == READ:
            if len(params) != 2 or params[0] + params[1] > TABLE_SIZE:
                return self._status(s, READ, ErrorBits.RANGE if len(params) == 2 else ErrorBits.INSTRUCTION)
            return self._status(s, READ, 0, bytes(s.table[params[0] : params[0] + params[1]]))
        if code == WRITE and params:
            level = s.table[_STATUS_LEVEL]  # the level in force when the instruction arrived
            bits = s.write(params[0], params[1:])
            self._log(s, params[0], len(params) - 1)
            return self._status(s, WRITE, bits, level=level)
        if code == REG_WRITE and params:
            s.pending = (params[0], bytes(params[1:]))
            s.table[REG["registered"].address] = 1
            return self._status(s, REG_WRITE, 0)
        if code == ACTION:
            if s.pending is None:
                return self._status(s, ACTION, ErrorBits.INSTRUCTION)
            address, data = s.pending
            s.pending = None
            s.table[REG["registered"].address] = 0
            bits = s.write(address, data)
            self._log(s, address, len(data))
            return self._status(s, ACTION, bits)
        if code == RESET:
            present = bytes(s.table[36:44])
            reply = self._status(s, RESET, 0)
            s.table[:] = _DEFAULTS
            s.table[36:44] = present
            s.pending = None
            return reply
        return self._status(s, code, ErrorBits.INSTRUCTION)
