"""Bad replies a Protocol 1.0 bus can deliver, made from the good one: what the driver must take as a communication error.

``spoil(reply, kind, arg)`` is a pure function of a servo's status packet:

* ``cut``: only the first ``arg`` bytes arrive (0: none, a dropped reply);
* ``length``: the length byte reads ``arg``, the rest as sent;
* ``id``: the reply comes from servo ``arg`` (checksum recomputed: a clean reply, someone else's);
* ``checksum``: the checksum byte is wrong;
* ``extra``: one more byte, ``arg``, after the reply;
* ``lead``: one byte, ``arg``, before the reply (line noise);
* ``stale``: a clean status of another shape from the same servo (``arg`` parameter bytes) arrives first,
  as a reply to an earlier request that came after its timeout does;
* ``trail``: after the reply, a clean copy of it with other data, left waiting in the receive buffer for
  whatever the host sends next (a broadcast: goal sync write, torque off).

``BadReply`` says which replies to spoil (by instruction, servo ID and address) and how many; a
``VirtualBus`` applies its ``spoiler``'s list of them (the in-process dry run's ``SimRig.core.bus``).
"""

from __future__ import annotations

from dataclasses import dataclass

from hilgait.robot.protocol1 import Packet, encode

KINDS = ("cut", "length", "id", "checksum", "extra", "lead", "stale", "trail")


def spoil(reply: bytes, kind: str, arg: int = 0) -> bytes:
    """``reply`` (one status packet ``FF FF ID LEN ERR P... CHK``) as it arrives spoiled ``kind``-wise."""
    servo_id, error, params = reply[2], reply[4], reply[5:-1]
    if kind == "cut":
        return reply[:arg]
    if kind == "length":
        return reply[:3] + bytes((arg & 0xFF,)) + reply[4:]
    if kind == "id":
        return encode(arg, error, params)
    if kind == "checksum":
        return reply[:-1] + bytes((reply[-1] ^ 0xFF,))
    if kind == "extra":
        return reply + bytes((arg & 0xFF,))
    if kind == "lead":
        return bytes((arg & 0xFF,)) + reply
    if kind == "stale":
        return encode(servo_id, 0, bytes(range(1, arg + 1))) + reply
    if kind == "trail":
        return reply + encode(servo_id, error, bytes(b ^ 0x55 for b in params))
    raise ValueError(f"unknown bad reply {kind!r}: use one of {', '.join(KINDS)}")


@dataclass(frozen=True)
class BadReply:
    """Spoil the replies to requests matching ``instruction``, ``servo_id`` and ``address`` (None: any); ``times`` of them (0: all)."""

    kind: str
    arg: int = 0
    instruction: int | None = None
    servo_id: int | None = None
    address: int | None = None  # the first parameter of a READ or WRITE
    times: int = 1

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown bad reply {self.kind!r}: use one of {', '.join(KINDS)}")

    def matches(self, request: Packet) -> bool:
        return (
            (self.instruction is None or request.code == self.instruction)
            and (self.servo_id is None or request.id == self.servo_id)
            and (self.address is None or request.params[:1] == bytes((self.address,)))
        )


class Spoiler:
    """The bad replies still to deliver, in order; the first rule that matches a request spoils its reply."""

    def __init__(self) -> None:
        self._rules: list[list] = []  # [rule, how many left (None: all)]
        self.spoiled = 0

    def add(self, rule: BadReply) -> None:
        self._rules.append([rule, rule.times or None])

    def clear(self) -> None:
        self._rules.clear()

    def apply(self, request: Packet, reply: bytes) -> bytes:
        for entry in self._rules:
            rule, left = entry
            if rule.matches(request):
                if left is not None:
                    entry[1] = left - 1
                    if entry[1] == 0:
                        self._rules.remove(entry)
                self.spoiled += 1
                return spoil(reply, rule.kind, rule.arg)
        return reply
