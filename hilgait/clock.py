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


class Stepper(Protocol):
    """What simulated time drives: something that must run at its own step times (a physics step, a sensor sample)."""

    def next_step_at(self) -> float:
        """When the next step is due (clock seconds)."""
        ...

    def step(self, now: float) -> None:
        """Run the step due at ``now``; afterwards ``next_step_at()`` is later than ``now``."""
        ...


class SimClock:
    """Simulated time that moves only when asked: ``sleep_until(t)`` runs ``stepper`` at each step time up to ``t``, then sets ``now() = t``.

    Nothing here reads the wall clock, so whatever runs on it runs the same at any host load. Without a
    stepper it is a plain settable clock (a bus or a sensor on its own, in a test).
    """

    def __init__(self, t0: float = 0.0, stepper: Stepper | None = None) -> None:
        self._t = float(t0)
        self.stepper = stepper
        self._stepping = False

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        if self._stepping:
            raise RuntimeError("SimClock.sleep_until called from inside a step: a step must not wait")
        stepper = self.stepper
        if stepper is not None:
            self._stepping = True
            try:
                while (at := stepper.next_step_at()) <= t:
                    self._t = max(self._t, at)
                    stepper.step(self._t)
            finally:
                self._stepping = False
        self._t = max(self._t, float(t))
