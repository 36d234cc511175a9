"""The comparison's statistics: pure functions over 1-D samples (bootstrap intervals, the rank test, power).

- The bootstrap is scipy's percentile bootstrap of the mean (``N_RESAMPLES``
  resamples, seeded with ``BOOTSTRAP_SEED``: the same values give the same
  intervals); below 2 values there is no interval.
- The rank test is ``scipy.stats.mannwhitneyu`` (two-sided; exact without ties
  at small n). With n1 and n2 values it cannot give a p below
  2 / C(n1 + n2, n1); when that is above ``ALPHA`` there is no p, only how many
  values would be needed.
- Power: ``rewalks_for_difference``, values per group to detect a difference
  delta at noise sigma, normal approximation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

BOOTSTRAP_SEED = 14
N_RESAMPLES = 9999
ALPHA = 0.05
POWER = 0.8
DELTA_SPEED = 0.02  # m/s: the difference the operator's guide asks to detect
Values = Sequence[float] | np.ndarray  # a 1-D sample


def bootstrap_ci(sample: Values, seed: int = BOOTSTRAP_SEED, n_resamples: int = N_RESAMPLES, level: float = 0.95) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``sample``; None below 2 values.

    Resample i: x[rng.integers(0, n, n)] with rng = default_rng(seed); the
    interval is the (1 - level)/2 and (1 + level)/2 percentiles of the resampled means.
    """
    x = np.asarray(sample, dtype=float)
    if len(x) < 2:
        return None
    r = stats.bootstrap((x,), np.mean, n_resamples=n_resamples, method="percentile", confidence_level=level, rng=np.random.default_rng(seed), vectorized=True)
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def bootstrap_difference_ci(
    a: Values, b: Values, seed: int = BOOTSTRAP_SEED, n_resamples: int = N_RESAMPLES, level: float = 0.95
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of mean(a) - mean(b), a and b resampled independently; None if either has < 2 values."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(x) < 2 or len(y) < 2:
        return None

    def diff(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(u, axis=axis) - np.mean(v, axis=axis)

    r = stats.bootstrap((x, y), diff, n_resamples=n_resamples, method="percentile", confidence_level=level, rng=np.random.default_rng(seed), vectorized=True)
    return float(r.confidence_interval.low), float(r.confidence_interval.high)


def smallest_p(n1: int, n2: int) -> float:
    """The smallest two-sided p-value a rank test of n1 against n2 values can give: 2 / C(n1 + n2, n1) (no ties)."""
    if n1 < 1 or n2 < 1:
        return 1.0
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))


def walks_needed(alpha: float = ALPHA, n_other: int | None = None) -> int | None:
    """The fewest values per group (or, given ``n_other`` in the other group, in this one) that let the rank test reach ``alpha``."""
    if n_other is not None and n_other < 1:
        return None
    for n in range(1, 10_000):
        if smallest_p(n, n if n_other is None else n_other) <= alpha:
            return n
    return None


@dataclass(frozen=True)
class RankTest:
    """Mann-Whitney U of a against b (two-sided): U of a, its p-value, or ``p`` None with how many values would be needed."""

    n1: int
    n2: int
    u: float
    p: float | None  # None: not enough values for the test to reach ALPHA
    needed: int | None  # values per group that would be enough (equal groups)
    needed_smaller: int | None  # or values in the smaller group, with the larger as it is

    @property
    def enough(self) -> bool:
        return self.p is not None

    def describe(self, unit: str = "walks") -> str:
        if self.enough:
            return f"U = {self.u:g}, p = {self.p:.3g} ({self.n1} vs {self.n2} {unit})"
        more = f", or {self.needed_smaller} in the smaller group" if self.needed_smaller and self.n1 != self.n2 else ""
        return (
            f"not enough {unit} ({self.n1} vs {self.n2}: the smallest attainable p is {smallest_p(self.n1, self.n2):.3g} > {ALPHA}; "
            f"needs {self.needed} per group{more})"
        )


def rank_test(a: Values, b: Values, alpha: float = ALPHA) -> RankTest:
    """Mann-Whitney U (scipy, two-sided) of a against b, refusing a p-value when 2 / C(n1 + n2, n1) > alpha."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n1, n2 = len(x), len(y)
    u = float(stats.mannwhitneyu(x, y, alternative="two-sided").statistic) if n1 and n2 else math.nan
    needed, smaller = walks_needed(alpha), walks_needed(alpha, max(n1, n2))
    if smallest_p(n1, n2) > alpha:
        return RankTest(n1, n2, u, None, needed, smaller)
    p = float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)
    return RankTest(n1, n2, u, p, needed, smaller)


def z_power(alpha: float = ALPHA, power: float = POWER) -> float:
    """z_{1-alpha/2} + z_{power}: the normal quantiles of a two-sided test at ``alpha`` with ``power``."""
    return float(stats.norm.ppf(1.0 - alpha / 2.0) + stats.norm.ppf(power))


def rewalks_for_difference(sigma: float, delta: float = DELTA_SPEED, alpha: float = ALPHA, power: float = POWER) -> int:
    """Walks per group to detect a mean difference ``delta`` at noise ``sigma`` (two-sided, normal approximation).

    n = 2 (z_{1-alpha/2} + z_{power})^2 sigma^2 / delta^2, rounded up (at least 1).
    """
    z = z_power(alpha, power)
    return max(1, math.ceil(2.0 * z * z * sigma * sigma / (delta * delta)))


def pooled_std(samples: Sequence[Values]) -> tuple[float, int] | None:
    """Pooled within-sample std, sqrt(sum (n_i - 1) s_i^2 / sum (n_i - 1)), and its degrees of freedom; None without a sample of 2."""
    parts = [np.asarray(s, dtype=float) for s in samples if len(s) >= 2]
    dof = sum(len(s) - 1 for s in parts)
    if not dof:
        return None
    return float(math.sqrt(sum(((s - s.mean()) ** 2).sum() for s in parts) / dof)), dof


def mean_std(x: Values, ddof: int = 1) -> tuple[float, float]:
    """Mean and std (``ddof``) of ``x``: nan for an empty sample, the std nan below 2 values."""
    x = np.asarray(x, dtype=float)
    if not len(x):
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=ddof)) if len(x) >= 2 else math.nan
