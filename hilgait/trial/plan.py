"""A trial's plan: how many periods, warm-up and control tick (the same for the sync and asyncio loops)."""

from __future__ import annotations

from dataclasses import dataclass

from hilgait.errors import UserError
from hilgait.gait.controller import GaitTiming


@dataclass(frozen=True)
class TrialConfig:
    periods: int = 12
    warmup_periods: int = 2
    tick_hz: float = 100.0
    timing: GaitTiming = GaitTiming()

    def __post_init__(self) -> None:
        if self.periods < 1 or self.warmup_periods < 0:
            raise UserError(f"periods must be >= 1 and warmup_periods >= 0, got {self.periods}, {self.warmup_periods}")
        ticks = self.timing.period * self.tick_hz
        if not self.tick_hz > 0 or abs(ticks - round(ticks)) > 1e-9:
            raise UserError(f"tick_hz x period must be a whole number of ticks, got {self.tick_hz} Hz x {self.timing.period} s")

    @property
    def ticks_per_period(self) -> int:
        return round(self.timing.period * self.tick_hz)
