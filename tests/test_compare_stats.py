"""The comparison's statistics (``hilgait.trials.app.compare.stats``), property-tested: what must hold for any sample, not one hand case."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hilgait.trials.app.compare.stats import (
    ALPHA,
    bootstrap_ci,
    bootstrap_difference_ci,
    mean_std,
    pooled_std,
    rank_test,
    rewalks_for_difference,
    smallest_p,
    walks_needed,
    z_power,
)

SPEED = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False, allow_infinity=False)  # m/s: any speed a walk can measure, and beyond
SAMPLE = st.lists(SPEED, min_size=2, max_size=12)
SMALL = st.lists(SPEED, min_size=0, max_size=1)
RESAMPLES = 199  # the properties hold at any count; few keep each example fast
FLOAT_TOL = 1e-12  # means of the same values summed in another order differ in the last bits
PROPERTY = settings(max_examples=60, deadline=None)


def _within(ci: tuple[float, float], low: float, high: float, scale: float = 1.0) -> bool:
    """low <= ci[0] <= ci[1] <= high, each within a float's rounding (a constant sample's percentiles can come out an ulp apart)."""
    tol = FLOAT_TOL * max(1.0, scale)
    return low - tol <= ci[0] <= ci[1] + tol and ci[1] <= high + tol


# -- bootstrap intervals ---------------------------------------------------------------------------


@PROPERTY
@given(c=SPEED, n=st.integers(2, 12), seed=st.integers(0, 2**31))
def test_the_interval_of_a_constant_sample_is_its_mean(c: float, n: int, seed: int) -> None:
    x = np.full(n, c)
    ci = bootstrap_ci(x, seed=seed, n_resamples=RESAMPLES)
    assert ci is not None
    assert ci == pytest.approx((x.mean(), x.mean()), abs=FLOAT_TOL) and _within(ci, c, c)


@PROPERTY
@given(x=SAMPLE, seed=st.integers(0, 2**31))
def test_the_interval_is_ordered_and_inside_the_range_of_the_sample(x: list[float], seed: int) -> None:
    ci = bootstrap_ci(x, seed=seed, n_resamples=RESAMPLES)
    assert ci is not None and _within(ci, min(x), max(x), max(map(abs, x)))


@PROPERTY
@given(x=SAMPLE, shift=SPEED, seed=st.integers(0, 2**31))
def test_shifting_the_sample_shifts_the_interval(x: list[float], shift: float, seed: int) -> None:
    """The same seed draws the same resamples: the interval moves with the data."""
    a = bootstrap_ci(x, seed=seed, n_resamples=RESAMPLES)
    b = bootstrap_ci(np.asarray(x) + shift, seed=seed, n_resamples=RESAMPLES)
    assert a is not None and b is not None
    assert b == pytest.approx((a[0] + shift, a[1] + shift), abs=1e-9)


@PROPERTY
@given(x=SAMPLE, y=SAMPLE, seed=st.integers(0, 2**31))
def test_the_difference_interval_lies_within_the_extreme_differences(x: list[float], y: list[float], seed: int) -> None:
    ci = bootstrap_difference_ci(x, y, seed=seed, n_resamples=RESAMPLES)
    assert ci is not None and _within(ci, min(x) - max(y), max(x) - min(y), 2.0 * max(map(abs, x + y)))


@PROPERTY
@given(x=SAMPLE, c=SPEED, n=st.integers(2, 12), seed=st.integers(0, 2**31))
def test_against_a_constant_sample_the_difference_interval_is_the_interval_moved(x: list[float], c: float, n: int, seed: int) -> None:
    """x's resamples are drawn first, as the one-sample bootstrap draws them; a constant sample's resamples all have its mean."""
    d = bootstrap_difference_ci(x, np.full(n, c), seed=seed, n_resamples=RESAMPLES)
    a = bootstrap_ci(x, seed=seed, n_resamples=RESAMPLES)
    assert d is not None and a is not None
    assert d == pytest.approx((a[0] - c, a[1] - c), abs=1e-9)


@PROPERTY
@given(small=SMALL, other=SAMPLE)
def test_no_interval_below_two_values(small: list[float], other: list[float]) -> None:
    assert bootstrap_ci(small) is None
    assert bootstrap_difference_ci(small, other) is None and bootstrap_difference_ci(other, small) is None


# -- the rank test -----------------------------------------------------------------------------------


@PROPERTY
@given(x=st.lists(SPEED, min_size=1, max_size=12), y=st.lists(SPEED, min_size=1, max_size=12))
def test_mann_whitney_u_of_both_orders_adds_up_to_n1_n2(x: list[float], y: list[float]) -> None:
    """U counts the pairs (a, b) with a > b, ties a half: each pair is counted once in U1 or U2 (halves sum exactly in binary)."""
    ab, ba = rank_test(x, y), rank_test(y, x)
    assert (ab.n1, ab.n2) == (ba.n2, ba.n1) == (len(x), len(y))
    assert ab.u + ba.u == len(x) * len(y)
    assert 0.0 <= ab.u <= len(x) * len(y)
    assert (ab.p is None) == (ba.p is None) == (smallest_p(len(x), len(y)) > ALPHA)
    if ab.p is not None and ba.p is not None:
        assert ab.p == pytest.approx(ba.p, rel=1e-9)  # two-sided: the order does not matter
        assert 0.0 < ab.p <= 1.0


@PROPERTY
@given(x=st.lists(SPEED, min_size=4, max_size=10, unique=True), y=st.lists(SPEED, min_size=4, max_size=10, unique=True))
def test_without_ties_no_p_below_the_smallest_attainable(x: list[float], y: list[float]) -> None:
    assume(not set(x) & set(y))
    t = rank_test(x, y)
    assert t.p is not None and t.p >= smallest_p(len(x), len(y)) * (1.0 - 1e-9)


@PROPERTY
@given(n1=st.integers(1, 30), n2=st.integers(1, 30))
def test_the_smallest_p_falls_with_more_values(n1: int, n2: int) -> None:
    assert smallest_p(n1 + 1, n2) <= smallest_p(n1, n2) and smallest_p(n1, n2) == smallest_p(n2, n1)


@PROPERTY
@given(alpha=st.floats(min_value=1e-4, max_value=0.5), n_other=st.integers(1, 40))
def test_walks_needed_is_the_fewest_that_reach_alpha(alpha: float, n_other: int) -> None:
    """None only when no group under 10 000 values reaches it (one value against 1 reaches 1e-4 only at 19 999)."""
    for other in (None, n_other):

        def p(k: int, other: int | None = other) -> float:
            return smallest_p(k, k if other is None else other)

        n = walks_needed(alpha, other)
        if n is None:
            assert p(9_999) > alpha
            continue
        assert p(n) <= alpha
        assert n == 1 or p(n - 1) > alpha


# -- power -------------------------------------------------------------------------------------------


SIGMA = st.floats(min_value=0.0, max_value=0.2)
DELTA = st.floats(min_value=1e-3, max_value=0.5)


@PROPERTY
@given(sigma=SIGMA, d1=DELTA, d2=DELTA)
def test_a_larger_effect_needs_no_more_walks(sigma: float, d1: float, d2: float) -> None:
    small, large = sorted((d1, d2))
    assert rewalks_for_difference(sigma, large) <= rewalks_for_difference(sigma, small)


@PROPERTY
@given(s1=SIGMA, s2=SIGMA, delta=DELTA)
def test_more_noise_needs_no_fewer_walks(s1: float, s2: float, delta: float) -> None:
    low, high = sorted((s1, s2))
    assert rewalks_for_difference(low, delta) <= rewalks_for_difference(high, delta)


@PROPERTY
@given(sigma=SIGMA, delta=DELTA, p1=st.floats(0.5, 0.99), p2=st.floats(0.5, 0.99))
def test_more_power_needs_no_fewer_walks(sigma: float, delta: float, p1: float, p2: float) -> None:
    low, high = sorted((p1, p2))
    assert rewalks_for_difference(sigma, delta, power=low) <= rewalks_for_difference(sigma, delta, power=high)


@PROPERTY
@given(sigma=SIGMA, delta=DELTA)
def test_the_walks_are_the_normal_bound_rounded_up(sigma: float, delta: float) -> None:
    """n = ceil(2 z^2 sigma^2 / delta^2), at least 1: enough, and one fewer would not be (beyond a float's rounding)."""
    z = z_power()
    bound = 2.0 * z * z * sigma * sigma / (delta * delta)
    n = rewalks_for_difference(sigma, delta)
    assert n >= 1 and n >= bound * (1.0 - 1e-12)
    assert n == 1 or n - 1 < bound * (1.0 + 1e-12)


# -- spread ------------------------------------------------------------------------------------------


@PROPERTY
@given(x=SAMPLE)
def test_the_pooled_std_of_one_sample_is_its_sample_std(x: list[float]) -> None:
    pooled = pooled_std([x])
    assert pooled is not None and pooled[1] == len(x) - 1
    assert pooled[0] == pytest.approx(float(np.std(x, ddof=1)), rel=1e-9, abs=1e-12)
    assert mean_std(x) == pytest.approx((float(np.mean(x)), float(np.std(x, ddof=1))), rel=1e-12, abs=1e-15)


@PROPERTY
@given(samples=st.lists(SAMPLE, min_size=1, max_size=4), shifts=st.lists(SPEED, min_size=4, max_size=4), singles=st.lists(SMALL, max_size=3))
def test_the_pooled_std_ignores_each_samples_mean_and_samples_of_one(samples: list[list[float]], shifts: list[float], singles: list[list[float]]) -> None:
    pooled = pooled_std(samples)
    moved = pooled_std([list(np.asarray(s) + k) for s, k in zip(samples, shifts)] + singles)
    assert pooled is not None and moved is not None
    assert moved[1] == pooled[1] == sum(len(s) - 1 for s in samples)
    assert moved[0] == pytest.approx(pooled[0], rel=1e-6, abs=1e-9)


@PROPERTY
@given(x=SMALL)
def test_no_spread_below_two_values(x: list[float]) -> None:
    assert pooled_std([x]) is None
    m, s = mean_std(x)
    assert math.isnan(s) and (math.isnan(m) if not x else m == x[0])
