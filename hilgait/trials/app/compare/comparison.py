"""Sessions grouped for comparison (by morphology, optimizer, seed or what walked them), refusing what cannot be compared.

- **The unit compared.** Walks of one session's best when every group is one
  session on a noisy robot (rig or dry run); otherwise sessions, each by the
  mean of its best gait's walks. A twin session is deterministic (a re-walk
  repeats the number), so the twin's unit is always the session.
- **Refused** (``UserError``, before anything is written): a folder that is not
  a session, a group without a valid trial, or trial settings or grouping
  factors other than the one compared (morphology, optimizer, what walked
  them) that differ between the sessions, without ``allow_mixed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.trials.app.compare.sessions import Session, expand, read_session
from hilgait.trials.app.compare.stats import pooled_std

GROUP_KEYS = ("morphology", "optimizer", "seed", "twin")
MORPHOLOGY_ORDER = ("active", "static", "nofoot")  # the paper's column order
TRIAL_SETTINGS = ("periods", "warmup_periods", "tick_hz", "gait_period", "duty")
CONTROLLED = ("morphology", "optimizer", "twin")  # held fixed between the groups, but for the one compared (``by``)



@dataclass
class Group:
    """The sessions that share a key (a morphology, an optimizer, a seed, what walked them)."""

    name: str
    sessions: list[Session]

    @property
    def deterministic(self) -> bool:
        return any(s.deterministic for s in self.sessions)

    def session_means(self, what: str) -> np.ndarray:
        return np.array([float(np.mean(getattr(s.best, what))) for s in self.sessions])

    def sample(self, unit: str, what: str = "speed") -> np.ndarray:
        """The values compared: the one session's walks, or one mean per session."""
        if unit == "walks":
            return np.asarray(getattr(self.sessions[0].best, what), dtype=float)
        return self.session_means(what)


@dataclass
class Comparison:
    """The groups in the order they are shown, and what one value of a group is (a walk, or a session's mean)."""

    by: str
    groups: list[Group]
    unit: str  # "walks" or "sessions"
    mixed: list[str] = field(default_factory=list)  # trial settings that differ (allowed with allow_mixed)

    @property
    def unit_text(self) -> str:
        if self.unit == "walks":
            return "walks of each group's one session's best gait"
        return "sessions, each by the mean speed of its best gait's walks (a twin session is deterministic: it counts once)"


def compare(paths: Sequence[Path], by: str = "morphology", allow_mixed: bool = False) -> Comparison:
    """Read and group the sessions, refusing what cannot be compared (nothing is written)."""
    if by not in GROUP_KEYS:
        raise UserError(f"--by {by!r}: not one of {', '.join(GROUP_KEYS)}")
    sessions = [read_session(f) for f in expand(paths)]
    grouped: dict[str, list[Session]] = {}
    for s in sessions:
        grouped.setdefault(s.key(by), []).append(s)
    order = sorted(grouped, key=lambda k: (MORPHOLOGY_ORDER.index(k) if by == "morphology" and k in MORPHOLOGY_ORDER else 99, k))
    groups = [Group(k, grouped[k]) for k in order]
    mixed = _mixed_settings(sessions) | _mixed_factors(sessions, by)
    if mixed and not allow_mixed:
        detail = "; ".join(f"{name} " + " vs ".join(f"{v} ({', '.join(n)})" for v, n in values.items()) for name, values in mixed.items())
        raise UserError(
            f"the sessions differ in more than their {by}: {detail}",
            f"compare sessions that differ only in their {by} (the same trial settings and, but for the one compared, the same morphology,"
            " optimizer and robot), or pass --allow-mixed (a difference is then not only theirs)",
        )
    noisy_single = all(len(g.sessions) == 1 and not g.deterministic for g in groups)
    return Comparison(by, groups, "walks" if noisy_single else "sessions", sorted(mixed))


def _mixed_settings(sessions: list[Session]) -> dict[str, dict[Any, list[str]]]:
    out: dict[str, dict[Any, list[str]]] = {}
    for name in TRIAL_SETTINGS:
        values: dict[Any, list[str]] = {}
        for s in sessions:
            values.setdefault(getattr(s.settings, name), []).append(s.name)
        if len(values) > 1:
            out[name] = values
    return out


def _mixed_factors(sessions: list[Session], by: str) -> dict[str, dict[Any, list[str]]]:
    """The grouping factors other than ``by`` that differ between sessions: a comparison by optimizer over a static and
    an active session would credit the optimizer with the feet. Seeds are replicates, never a factor held fixed."""
    out: dict[str, dict[Any, list[str]]] = {}
    for factor in (f for f in CONTROLLED if f != by):
        values: dict[Any, list[str]] = {}
        for s in sessions:
            values.setdefault(s.key(factor), []).append(s.name)
        if len(values) > 1:
            out[factor if factor != "twin" else "walked by"] = values
    return out


def trial_noise(comparison: Comparison) -> tuple[float, int, int] | None:
    """(sigma m/s, degrees of freedom, sessions) of the re-walks of one gait, pooled over the noisy sessions; None without 2 walks."""
    samples = [s.best.speed for g in comparison.groups for s in g.sessions if not s.deterministic and len(s.best.speed) >= 2]
    pooled = pooled_std(samples)
    return None if pooled is None else (pooled[0], pooled[1], len(samples))

