"""What a virtual rig injects, in one spec: bus faults (virtual AX-18s), encoder dropouts and lost camera frames.

The virtual bus reads ``drop``, ``corrupt``, ``heat``, ``silent``,
``voltage`` and ``usb_latency_ms`` (not a fault: the time a USB adapter adds
to every reply, 1-2 ms at a 1 ms latency timer, ~16 ms at the FTDI default); the virtual encoder ``encoder_dropouts``; the synthetic camera
``lost_frames``. A dry run stores the whole spec in its journal (JSON), so a
resumed dry run injects the same faults.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from hilgait.errors import UserError

SYNTAX = (
    "drop=F, corrupt=F, heat=SERVO:C, silent=AT:FOR, voltage=V, encoder_dropout=AT:FOR (may repeat), lost_frames=F, usb_latency_ms=MS, seed=N (comma-separated)"
)


class FaultsError(UserError):
    """A fault spec that cannot be read; the message names the item."""


@dataclass(frozen=True)
class Faults:
    """Fault injection; ``heat`` = (servo index, C): that servo starts at C; ``silent`` = (at s, for s)."""

    drop: float = 0.0  # fraction of bus replies never sent
    corrupt: float = 0.0  # fraction of bus replies with one byte flipped
    heat: tuple[int, float] | None = None
    silent: tuple[float, float] | None = None  # the bus goes silent ("unplugged")
    voltage: float = 12.0  # V, the supply every servo sees
    encoder_dropouts: tuple[tuple[float, float], ...] = ()  # (at s, for s) silent periods of the encoder
    lost_frames: float = 0.0  # fraction of camera frames dropped
    seed: int = 0
    usb_latency_ms: float = 0.0  # ms the USB adapter adds to every reply, on top of the wire time

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "lost_frames"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise FaultsError(f"--faults {name}={getattr(self, name)}: a fraction in [0, 1]")
        if not self.voltage > 0:
            raise FaultsError(f"--faults voltage={self.voltage}: volts > 0")
        if not 0.0 <= self.usb_latency_ms <= 100.0:
            raise FaultsError(f"--usb-latency-ms {self.usb_latency_ms:g}: ms in [0, 100]")

    def check_servos(self, n: int) -> None:
        """Refuse a ``heat`` index that is not one of the rig's ``n`` servos."""
        if self.heat is not None and not 0 <= self.heat[0] < n:
            raise FaultsError(f"--faults heat={self.heat[0]}:{self.heat[1]:g}: servo index {self.heat[0]} does not exist; use 0..{n - 1}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Faults:
        """The JSON form (lists for tuples) back into ``Faults``."""
        known = {f.name for f in fields(cls)}
        fix: dict[str, Any] = {
            k: (tuple(tuple(x) for x in v) if k == "encoder_dropouts" else tuple(v)) if isinstance(v, list) else v for k, v in d.items() if k in known
        }
        return cls(**fix)


def parse_faults(text: str, defaults: Faults = Faults()) -> Faults:
    """``drop=0.01,corrupt=0.01,heat=2:66,silent=20:2,voltage=11.1,encoder_dropout=5:0.3,lost_frames=0.05,seed=1``.

    heat = servo index:C (it starts that hot); silent and encoder_dropout = at s:for s
    (encoder_dropout may repeat). Keys not given keep ``defaults``.
    """
    f: dict[str, Any] = {}
    dropouts: list[tuple[float, float]] = []
    for item in filter(None, (x.strip() for x in text.split(","))):
        key, _, value = item.partition("=")
        try:
            if key in ("drop", "corrupt", "voltage", "lost_frames", "usb_latency_ms"):
                f[key] = float(value)
            elif key == "seed":
                f[key] = int(value)
            elif key in ("heat", "silent", "encoder_dropout"):
                a, b = value.split(":")
                pair = (int(a) if key == "heat" else float(a), float(b))
                if key == "encoder_dropout":
                    dropouts.append(pair)
                else:
                    f[key] = pair
            else:
                raise KeyError(key)
        except (ValueError, KeyError):
            raise FaultsError(f"--faults: cannot read {item!r}", f"use {SYNTAX}") from None
    if dropouts:
        f["encoder_dropouts"] = tuple(dropouts)
    values = {**defaults.to_dict(), **f}
    return Faults(**values)
