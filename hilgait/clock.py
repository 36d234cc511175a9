"""The ``Clock`` boundary: wall time on hardware, simulated time in the twin.

The trial runner only ever asks a clock for ``now()`` and to ``sleep_until(t)``;
the twin's clock advances physics instead of sleeping, so the same loop runs
faster than real time on the twin and in real time on the robot.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Seconds since an arbitrary, fixed origin (monotonic)."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return once ``now() >= t`` (immediately if it already is)."""
        ...


class WallClock:
    """Monotonic wall time; sleeps coarsely, then spins the last half millisecond."""

    def __init__(self, spin_s: float = 0.0005) -> None:
        self._spin_s = spin_s

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        while True:
            remaining = t - time.monotonic()
            if remaining <= 0.0:
                return
            if remaining > self._spin_s:
                time.sleep(remaining - self._spin_s)
