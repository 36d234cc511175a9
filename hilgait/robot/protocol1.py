"""Dynamixel Protocol 1.0 packets: encode, decode and checksum as pure functions.

Instruction ``FF FF ID LEN INST P... CHK`` and status ``FF FF ID LEN ERR P... CHK``
with LEN = len(P) + 2 and CHK = ~(ID + LEN + INST|ERR + sum(P)) & 0xFF. The
driver sends through dynamixel-sdk; these functions serve the virtual bus and
the tests, and decode error bytes into ``ServoFault``.
"""

from __future__ import annotations

from dataclasses import dataclass

from hilgait.robot.errors import ServoFault

BROADCAST_ID = 0xFE
PING, READ, WRITE, REG_WRITE, ACTION, RESET, SYNC_WRITE = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x83
INSTRUCTIONS = {PING: "ping", READ: "read", WRITE: "write", REG_WRITE: "reg_write", ACTION: "action", RESET: "reset", SYNC_WRITE: "sync_write"}


def checksum(body: bytes) -> int:
    """CHK = ~(ID + LEN + INST + sum(P)) & 0xFF over ``body`` = ID LEN INST P..."""
    return ~sum(body) & 0xFF


def encode(servo_id: int, code: int, params: bytes = b"") -> bytes:
    """One packet: ``code`` is the instruction (instruction packet) or the error byte (status packet)."""
    if not 0 <= servo_id <= 0xFE or not 0 <= code <= 0xFF or len(params) > 253:
        raise ValueError(f"bad packet fields: id {servo_id} (0..254), code {code} (0..255), {len(params)} params (<= 253)")
    body = bytes((servo_id, len(params) + 2, code)) + bytes(params)
    return b"\xff\xff" + body + bytes((checksum(body),))


@dataclass(frozen=True)
class Packet:
    id: int
    code: int  # instruction, or the error byte of a status packet
    params: bytes
    checksum_ok: bool = True


class PacketParser:
    """Byte stream -> packets. Skips garbage before a header; keeps partial packets for the next feed."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        if not self._buf and len(data) >= 6 and data[0] == data[1] == 0xFF != data[2] and data[3] >= 2 and len(data) == 4 + data[3]:
            raw = bytes(data)  # one whole packet and nothing else (every request the driver sends): what the loop below makes of it
            return [Packet(raw[2], raw[4], raw[5:-1], checksum(raw[2:-1]) == raw[-1])]
        self._buf += data
        out: list[Packet] = []
        while True:
            start = self._buf.find(b"\xff\xff")
            if start < 0:
                del self._buf[: max(len(self._buf) - 1, 0)]  # a trailing FF may begin a header
                return out
            del self._buf[:start]
            while len(self._buf) > 2 and self._buf[2] == 0xFF:  # FF FF FF ...: the header is the last pair
                del self._buf[0]
            if len(self._buf) < 4:
                return out
            length = self._buf[3]
            if length < 2:
                del self._buf[:2]
                continue
            end = 4 + length
            if len(self._buf) < end:
                return out
            raw = bytes(self._buf[:end])
            del self._buf[:end]
            out.append(Packet(raw[2], raw[4], raw[5:-1], checksum(raw[2:-1]) == raw[-1]))

    def pending(self) -> int:
        return len(self._buf)


def decode(raw: bytes) -> Packet:
    """Exactly one packet; ``ValueError`` names what is wrong (header, length, checksum)."""
    if len(raw) < 6 or raw[:2] != b"\xff\xff":
        raise ValueError(f"not a Protocol 1.0 packet (needs FF FF ID LEN ... CHK, >= 6 bytes): {raw.hex(' ')}")
    if raw[3] + 4 != len(raw):
        raise ValueError(f"length byte {raw[3]} says {raw[3] + 4} bytes, got {len(raw)}: {raw.hex(' ')}")
    if checksum(raw[2:-1]) != raw[-1]:
        raise ValueError(f"checksum 0x{raw[-1]:02x} should be 0x{checksum(raw[2:-1]):02x}: {raw.hex(' ')}")
    return Packet(raw[2], raw[4], raw[5:-1])


def check_status(servo_id: int, error: int) -> None:
    """Raise ``ServoFault(id, bits)`` if a status error byte is non-zero."""
    if error & 0x7F:
        raise ServoFault(servo_id, error)


def sync_write_params(address: int, size: int, data: dict[int, bytes]) -> bytes:
    """SYNC_WRITE parameters: address, size, then ID + ``size`` bytes per servo."""
    out = bytearray((address, size))
    for servo_id, values in data.items():
        if len(values) != size:
            raise ValueError(f"sync write of {size} bytes got {len(values)} for servo {servo_id}")
        out.append(servo_id)
        out += values
    return bytes(out)
