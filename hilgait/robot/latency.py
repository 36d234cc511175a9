"""The USB-serial latency timer (Linux): FTDI adapters such as the U2D2 hold short
replies for 16 ms by default, capping the bus at ~10 Hz. Check it and say the fix."""

from __future__ import annotations

import os
from pathlib import Path

UDEV_RULE = "udev/99-hilgait-usb-serial.rules"


def latency_timer_path(port: str, sysfs: Path = Path("/sys/bus/usb-serial/devices")) -> Path:
    """The sysfs file for ``port`` (a /dev/ttyUSB* device or a symlink to one)."""
    return sysfs / os.path.basename(os.path.realpath(port)) / "latency_timer"


def read_latency_ms(port: str, sysfs: Path = Path("/sys/bus/usb-serial/devices")) -> int | None:
    """The latency timer in ms, or None when the port has none (not a USB-serial adapter, not Linux)."""
    try:
        return int(latency_timer_path(port, sysfs).read_text().strip())
    except (OSError, ValueError):
        return None


def latency_advice(port: str, sysfs: Path = Path("/sys/bus/usb-serial/devices")) -> str | None:
    """None when the timer is fine (1 ms) or absent; otherwise the problem and the exact fix."""
    ms = read_latency_ms(port, sysfs)
    if ms is None or ms <= 1:
        return None
    path = latency_timer_path(port, sysfs)
    return (
        f"{port}: USB latency timer is {ms} ms (bus limited to ~{1000 // (ms + 1)} round trips/s). "
        f"Fix now: echo 1 | sudo tee {path}; "
        f"for good: sudo cp {UDEV_RULE} /etc/udev/rules.d/ && sudo udevadm control --reload && sudo udevadm trigger"
    )
