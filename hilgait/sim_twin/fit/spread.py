"""An ensemble's spread calibrated on the held-out gaits: the bootstrap members pushed away from the fit until the measured
speeds fall inside their range as often as they should.

A bootstrap over the logs measures their sampling uncertainty, not the model class's error: on a rig outside the twin's
family its members agree where all of them are wrong (docs/benchmarks.md, the outside rig's second pass), and "mean - k
std" cannot keep an optimizer away from such gaits. Calibration widens the members in the fit's own [0, 1] parameter box
(``FIT_RANGES``): member k's offset from the fit, ``x_k - x_1``, is multiplied by a scale (``SCALES``, smallest first) and
clipped to the box; the first scale whose members' [min, max] holds the measured held-out speed at least
``nominal_coverage(K)`` of the time is kept (none: the scale with the highest coverage). Member 1 stays the fit.

Why in the parameters and not in the speeds: widening the members' fitnesses around their mean by s, under "mean - k
std", is the statistic "mean - s k std" (a wider statistic, compared in docs/benchmarks.md); widening the constants makes
the members differ most where the gait is sensitive to what the logs left open.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hilgait.sim_twin.fit.spec import candidate, physics_value, to_unit
from hilgait.sim_twin.physics import TwinPhysics

SCALES = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0)  # the widenings tried after the bootstrap's own (1), smallest first


def nominal_coverage(k: int) -> float:
    """How often one more draw falls inside the [min, max] of ``k`` exchangeable draws: (k - 1) / (k + 1) (4/6 for K = 5)."""
    return (k - 1) / (k + 1)


def coverage(predicted: np.ndarray, measured: np.ndarray) -> float:
    """The fraction of trials whose measured speed lies inside the members' (K, n) [min, max]."""
    return float(np.mean((measured >= predicted.min(axis=0)) & (measured <= predicted.max(axis=0))))


def unit_coordinates(members: Sequence[TwinPhysics], params: Sequence[str]) -> np.ndarray:
    """(K, d): each member's fitted constants in the fit's [0, 1] box."""
    return np.array([[to_unit(k, physics_value(m, k)) for k in params] for m in members])


def inflate(x: np.ndarray, scale: float) -> np.ndarray:
    """(K, d) unit coordinates, row 0 the fit: every row's offset from row 0 times ``scale``, clipped to [0, 1]."""
    return np.clip(x[0] + scale * (x - x[0]), 0.0, 1.0)


def widened(members: Sequence[TwinPhysics], params: Sequence[str], scale: float) -> list[TwinPhysics]:
    """The members with their ``params`` offsets from member 1 (the fit, unchanged) times ``scale``."""
    x = inflate(unit_coordinates(members, params), scale)
    return [members[0], *(candidate(members[0], params, row) for row in x[1:])]


def calibrate(
    members: Sequence[TwinPhysics], params: Sequence[str], predicted: np.ndarray, measured: np.ndarray,
    predict: Callable[[Sequence[TwinPhysics]], np.ndarray], scales: Sequence[float] = SCALES,
) -> tuple[list[TwinPhysics], np.ndarray, dict[str, Any]]:
    """Widen ``members`` (K, member 1 the fit) until the held-out ``measured`` speeds fall inside their range at the nominal
    rate. ``predicted``: the members' (K, n) held-out speeds; ``predict(twins)``: the (len, n) speeds of other twins (a
    replay of the held-out trials). Returns the members kept, their predictions and the calibration's record."""
    target = nominal_coverage(len(members))
    kept = (coverage(predicted, measured), 1.0, list(members), predicted)
    tried = [(1.0, kept[0])]
    for s in scales:
        if kept[0] >= target:
            break
        twins = widened(members, params, s)
        p = np.vstack([predicted[:1], predict(twins[1:])])
        c = coverage(p, measured)
        tried.append((s, c))
        if c > kept[0]:
            kept = (c, s, twins, p)
    record = {
        "target_inside_range": target, "scale": kept[1], "reached": kept[0] >= target, "inside_range_before": tried[0][1],
        "scales_tried": [s for s, _ in tried], "inside_range_tried": [c for _, c in tried],
        "how": "each member's offset from the fit in the fit's [0, 1] box times the scale, clipped; calibrated on these held-out gaits",
    }
    return kept[2], kept[3], record
