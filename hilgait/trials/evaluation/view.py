"""What the operator's live view shows: plain state the rig evaluator updates and ``hilgait.trials.app.live`` renders."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class SessionView:
    """Everything the live view shows; the session updates it, the view renders it."""

    title: str = ""
    generation: int = 0
    generations: int = 0
    trial: int = 0  # trials done so far in this session (all kinds)
    slot: str = ""  # e.g. "7/24", "elite", "reference"
    status: str = "starting"
    phase: str = ""
    live_distance: float = 0.0
    live_speed: float = 0.0
    best_fitness: float = float("nan")
    best_speed: float = float("nan")
    joint_names: tuple[str, ...] = ()
    temperature: np.ndarray | None = None
    voltage: float = float("nan")
    trial_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=20))
    remaining_trials: int = 0
    prior: str = ""  # a bo session's twin prior: "weight 0.42, rho 0.31" (its weight in the model, its rank correlation so far)
    faults: deque[str] = field(default_factory=lambda: deque(maxlen=5))
    echo: Callable[[str], None] | None = None  # without the live view: where the plain log lines go

    def event(self, line: str) -> None:
        """One line of the session's log: a trial, a rest, a pause (printed when there is no live view)."""
        if self.echo is not None:
            self.echo(line)

    def eta_s(self) -> float:
        return float(np.mean(self.trial_seconds)) * self.remaining_trials if self.trial_seconds else float("nan")
