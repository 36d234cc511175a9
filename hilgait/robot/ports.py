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
    if "://" in port or "/" not in port or os.path.exists(port):
        return  # a URL-style port (pyserial's socket://, rfc2217://) or a bare name is checked when opened
    if os.path.islink(port):  # a link whose device is gone: the virtual rig's links outlive its ptys
        raise UserError(
            f"{key}: the {what} port {port} links to {os.readlink(port)}, which is gone",
            "a virtual rig's link: start  hilgait virtual-bus --link DIR  again and leave it running; a robot's: plug the adapter in",
        )
    if not port.startswith("/dev/"):  # a relative or folder path, as examples/virtual-rig.toml's links
        raise UserError(
            f"{key}: the {what} port {port} does not exist",
            f"rehearsing? start  hilgait virtual-bus --link {os.path.dirname(port) or '.'}  first and leave it running; else fix the port in the config",
        )
    here = serial_ports()
    raise UserError(
        f"{key}: the {what} port {port} does not exist (serial ports here: {', '.join(here) or 'none'})",
        "plug the adapter in, or fix the port in the config or with --port P; a stopped session continues with  hilgait evolve --resume DIR --port P",
    )
