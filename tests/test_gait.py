"""The gait controller: genome decoding, foot path, IK and the ankle kick (pure functions)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.errors import UserError
from hilgait.gait.ankle import kick, lift_kick
from hilgait.gait.controller import GaitTiming, joint_trajectory, leg_angles, static_ankle
from hilgait.gait.genome import ANKLE_GENES, SPLINE_GENES, decode, genes, genome_length, parse_genome, zero_stride_genome
from hilgait.gait.ik import leg_fk, leg_ik
from hilgait.gait.path import foot_path
from hilgait.morphology import ACTIVE, MORPHOLOGIES, NOFOOT, STATIC, morphology

MORPHS = [morphology(n) for n in MORPHOLOGIES]


@settings(max_examples=300, deadline=None)
@given(r=st.floats(0.0, 1.0), a=st.floats(-math.pi, math.pi), l1=st.floats(0.1, 0.3), l2=st.floats(0.1, 0.3))
def test_fk_of_ik_is_identity_over_the_reachable_workspace(r: float, a: float, l1: float, l2: float) -> None:
    d_min, d_max = abs(l1 - l2) + 1e-5, (l1 + l2) * (1 - 1e-5)
    d = d_min + r * (d_max - d_min)
    p = np.array([[d * math.sin(a), d * math.cos(a)]])
    q1, q2, clamped = leg_ik(p, l1, l2)
    assert not clamped.any()
    assert np.abs(leg_fk(q1, q2, l1, l2) - p).max() < 1e-4  # 0.1 mm
    assert q2[0] >= 0.0  # the knee folds backward


def test_unreachable_targets_are_clamped_to_the_workspace_edge_and_counted() -> None:
    far = np.array([[0.3, 0.5], [0.0, 0.0]])  # beyond reach, and at the hip itself
    q1, q2, clamped = leg_ik(far, 0.22, 0.22)
    assert clamped.tolist() == [True, True]
    reach = np.hypot(*leg_fk(q1, q2, 0.22, 0.22).T)
    assert reach[0] == pytest.approx(0.44, rel=1e-4)
    assert np.isfinite(q1).all() and np.isfinite(q2).all()


@pytest.mark.parametrize("morph", MORPHS, ids=MORPHOLOGIES)
def test_decode_maps_zero_and_one_to_table_1_bounds(morph) -> None:
    n = genome_length(morph)
    lo, hi = decode(np.zeros(n), morph), decode(np.ones(n), morph)
    for gene in genes(morph):
        assert getattr(lo, gene.name) == pytest.approx(gene.low)
        assert getattr(hi, gene.name) == pytest.approx(gene.high)
    assert n == (9 if morph.name == "active" else 6)


def test_table_1_ranges_in_its_own_units() -> None:
    mm = {g.name: (round(g.low * 1000), round(g.high * 1000)) for g in SPLINE_GENES}
    assert mm == {
        "touch_down_x": (0, 235), "touch_down_control_x": (0, 235), "touch_down_control_y": (285, 325),
        "lift_off_x": (-235, 0), "lift_off_control_x": (-325, 0), "lift_off_control_y": (285, 325),
    }
    amount, speed, offset = ANKLE_GENES
    assert math.degrees(amount.high) == pytest.approx(90) and math.degrees(speed.high) == pytest.approx(270)
    assert (offset.low, offset.high) == (0.0, 1.0)


def test_out_of_range_genes_are_clamped_as_in_the_paper() -> None:
    g = np.array([1.7, -3.0, 0.5, 0.5, 0.5, 2.0])
    assert decode(g, NOFOOT) == decode(np.clip(g, 0, 1), NOFOOT)


@pytest.mark.parametrize("bad", [[0.5] * 5, [0.5] * 7, [[0.5] * 6], [0.5] * 5 + [math.nan], [0.5] * 5 + [math.inf]])
def test_wrong_length_or_non_finite_genome_is_a_clear_value_error(bad) -> None:
    with pytest.raises(ValueError, match="genome"):
        joint_trajectory(bad, NOFOOT, np.zeros(1))


def test_parse_genome_names_the_problem() -> None:
    with pytest.raises(UserError, match="comma-separated"):
        parse_genome("0.1,zero", NOFOOT)
    assert parse_genome("0,0,0,1,1,1", NOFOOT).tolist() == [0, 0, 0, 1, 1, 1]


genome_values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2.0, 3.0))


@settings(max_examples=150, deadline=None)
@given(data=st.data(), name=st.sampled_from(MORPHOLOGIES))
def test_any_genome_gives_targets_within_joint_limits_or_a_value_error(data, name: str) -> None:
    morph = morphology(name)
    n = data.draw(st.sampled_from([genome_length(morph)] * 4 + [genome_length(morph) + 1, 0]))
    genome = data.draw(st.lists(genome_values, min_size=n, max_size=n))
    try:
        traj = joint_trajectory(genome, morph, np.linspace(0.0, 2.0, 201))
    except ValueError:
        assert len(genome) != genome_length(morph) or not np.isfinite(genome).all()
        return
    assert np.isfinite(traj.q).all()
    assert (traj.q >= np.asarray(morph.lower)).all() and (traj.q <= np.asarray(morph.upper)).all()


def test_foot_path_is_continuous_and_hits_touchdown_and_liftoff() -> None:
    params = decode([0.8, 0.6, 0.2, 0.2, 0.4, 0.2], NOFOOT)
    duty, h = 0.6, NOFOOT.stance_height
    phase = np.linspace(0.0, 1.0, 4001)
    xy, lift = foot_path(params, phase, h, duty)
    assert np.abs(np.diff(xy, axis=0)).max() < 2e-3  # no jumps, also across the two state changes
    assert xy[0].tolist() == pytest.approx([params.touch_down_x, h])
    i = np.searchsorted(phase, duty)
    assert xy[i].tolist() == pytest.approx([params.lift_off_x, h], abs=1e-3)
    ground = np.isnan(lift)
    assert np.all(xy[ground, 1] == h) and np.all(xy[~ground, 1] <= h)


def test_legs_are_half_a_period_out_of_phase() -> None:
    g = [0.8, 0.6, 0.2, 0.2, 0.4, 0.2]
    traj = joint_trajectory(g, NOFOOT, np.array([0.0, 0.5, 0.25, 0.75]))
    left, right = traj.q[:, :2], traj.q[:, 2:]
    np.testing.assert_allclose(left[0], right[1])
    np.testing.assert_allclose(left[2], right[3])


def _foot_angle(q: np.ndarray) -> np.ndarray:
    return q[:, 0] - q[:, 1] + q[:, 2]


def test_static_ankle_is_locked_and_the_foot_is_flat_in_the_neutral_pose() -> None:
    params = decode(zero_stride_genome(STATIC), STATIC)
    q, _ = leg_angles(params, STATIC, np.array([0.0, 0.3]), GaitTiming())
    assert np.all(q[:, 2] == static_ankle(STATIC))
    assert _foot_angle(q) == pytest.approx([0.0, 0.0], abs=1e-9)


def test_active_foot_is_flat_in_the_ground_state_and_kicks_toe_down_in_lift() -> None:
    g = np.array([0.8, 0.6, 0.2, 0.2, 0.4, 0.2, 0.6, 0.8, 0.1])
    timing = GaitTiming()
    phase = np.linspace(0.0, 0.999, 1000)
    q, _ = leg_angles(decode(g, ACTIVE), ACTIVE, phase, timing)
    ground = phase < timing.duty
    assert np.abs(_foot_angle(q[ground])).max() < 1e-9
    assert _foot_angle(q[~ground]).min() < -math.radians(20)  # a real kick: toe down by > 20 deg
    assert _foot_angle(q[-1:])[0] == pytest.approx(0.0, abs=1e-3)  # tapered back to parallel at touchdown


def test_kick_peaks_at_amount_after_amount_over_speed() -> None:
    amount, speed = math.radians(60), math.radians(240)
    t_peak = amount / speed
    tau = np.linspace(0, 3 * t_peak, 3001)
    k = kick(tau, amount, speed)
    assert k.max() == pytest.approx(amount, rel=1e-6)
    assert tau[np.argmax(k)] == pytest.approx(t_peak, rel=1e-2)
    assert k[0] == 0.0 and k[-1] < 0.01 * amount
    assert not kick(tau, 0.0, speed).any() and not kick(tau, amount, 0.0).any()


@pytest.mark.parametrize("amount", [1e-310, 5e-324, 1e-12])
def test_a_vanishing_kick_is_zero_not_nan(amount: float) -> None:
    """Found by hypothesis through the driver: speed / amount overflowed to inf, and 0 * inf is NaN."""
    k = kick(np.array([0.0, 1e-3, 0.2]), amount, math.radians(270))
    assert np.isfinite(k).all() and np.abs(k).max() <= amount
    g = np.array([0.8, 0.6, 0.2, 0.2, 0.4, 0.2, amount, 1.0, 0.0])
    assert np.isfinite(joint_trajectory(g, ACTIVE, np.linspace(0, 1, 101)).q).all()


def test_kick_starts_at_the_offset_and_is_zero_on_the_ground() -> None:
    s = np.array([np.nan, 0.1, 0.29, 0.31, 0.5])
    k = lift_kick(s, 0.4, math.radians(45), math.radians(200), offset=0.3)
    assert k[0] == 0.0 and k[1] == 0.0 and k[2] == 0.0
    assert k[3] > 0.0 and k[4] > k[3]
