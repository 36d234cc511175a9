"""A trial's outcome: a result, or a typed reason why there is none; and the ``Evaluator`` seam that yields them.

An invalid trial is re-run by the session. Its ``Invalid`` kind decides what
follows, never its text: whether it counts as a failed attempt of the genome
(an operator's pause or skip, or a host too loaded to keep the tick, says
nothing about the gait), and whether the robot is made limp before the next
trial (anything the robot stopped, and the operator's pause).
"""

from __future__ import annotations

import enum
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hilgait.trial.log import TrialRecord
from hilgait.trial.result import TrialResult


class Invalid(enum.Enum):
    """Why a trial has no score. The value is the journal's label (the text before the detail)."""

    OVERHEAT = "overheat"
    VOLTAGE = "voltage"
    OVERLOAD = "overload"
    SERVO_FAULT = "servo fault"
    BUS_LOST = "bus lost"
    TRACKING_LOST = "tracking lost"
    OVERRUN = "control loop overrun"
    PAUSED = "paused"
    SKIPPED = "skipped"
    ABORTED = "aborted"
    ERROR = "error"

    @property
    def counts_as_attempt(self) -> bool:
        """Whether this counts against the genome's allowed attempts: only what the gait itself can cause.

        A blocked joint, an overheated servo or a servo fault count; the operator's actions, a host
        too loaded to keep the tick, a lost bus or lost tracking and a flat battery say nothing about
        the gait, so they never use up its attempts (the session stops after ``MAX_UNCOUNTED`` of them).
        """
        return self in (Invalid.OVERLOAD, Invalid.OVERHEAT, Invalid.SERVO_FAULT, Invalid.ERROR)

    @property
    def limp_after(self) -> bool:
        """Torque off before the next trial: the robot stopped this one (or the operator did); lost tracking and skips keep it on."""
        return self not in (Invalid.TRACKING_LOST, Invalid.SKIPPED)

    @classmethod
    def from_label(cls, label: str | None) -> Invalid:
        """The kind of a journal reason written as ``"<label>: <detail>"`` (journals of schema 1 stored only the text)."""
        text = (label or "").strip()
        for kind in sorted(cls, key=lambda k: -len(k.value)):
            if text.startswith(kind.value):
                return kind
        return cls.ERROR


@dataclass(frozen=True)
class Outcome:
    """One trial's result, or (``invalid`` set) why it has none; ``extra`` is what the rig measured besides the score,
    ``log`` its per-tick log (the journal saves it as a sidecar file and names it in ``extra["log"]``)."""

    result: TrialResult | None
    invalid: Invalid | None = None
    detail: str = ""
    extra: dict[str, Any] | None = None
    log: TrialRecord | None = None

    @classmethod
    def failed(cls, kind: Invalid, detail: str, extra: dict[str, Any] | None = None) -> Outcome:
        return cls(None, kind, detail, extra)

    @property
    def valid(self) -> bool:
        return self.invalid is None

    @property
    def reason(self) -> str | None:
        """The journal's text: ``"<kind>: <detail>"``, or None for a valid trial."""
        if self.invalid is None:
            return None
        return f"{self.invalid.value}: {self.detail}" if self.detail else self.invalid.value


class Evaluator(Protocol):
    """Walks genomes: the twin (serial, pool, Ray) or the rig, one genome at a time."""

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        """Evaluate each genome; yield its outcome in input order, as each finishes."""
        ...

    def close(self) -> None:
        """Release workers, bullet clients or the robot."""
        ...
