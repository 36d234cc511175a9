"""Serial ports: which exist here, and a clear refusal for one that does not (a typo'd ``/dev/ttyUSB1``)."""

from __future__ import annotations

import os

from serial.tools import list_ports

from hilgait.errors import UserError


def serial_ports() -> list[str]:
    """The serial devices this machine has now (USB adapters, ACM boards), sorted."""
    return sorted(p.device for p in list_ports.comports())


def require_port(port: str, what: str, key: str) -> None:
    """Refuse a device path that does not exist, naming the config ``key``, the ports that do, and the fix."""
    if not port.startswith("/dev/") or os.path.exists(port):
        return  # a pty or a URL-style port (pyserial's socket://, rfc2217://) is checked when opened
    here = serial_ports()
    raise UserError(
        f"{key}: the {what} port {port} does not exist (serial ports here: {', '.join(here) or 'none'})",
        "plug the adapter in, or fix the port in the config or with --port P; a stopped session continues with  hilgait evolve --resume DIR --port P",
    )
