"""End to end: a twin trial measured by virtual encoder (pty) + synthetic camera + tracker + Kalman filter."""

from __future__ import annotations

import pytest

from hilgait.sim_twin.odometry_trial import odometry_trial

pytestmark = pytest.mark.realtime  # the virtual encoder streams in real time

TOLERANCE = 0.005  # the stated target: fused distance within 0.5 % of the ground truth


def test_fused_distance_matches_ground_truth_with_faulty_sensors() -> None:
    r = odometry_trial(
        "active",
        drop=0.05,  # 5 % of camera frames lost
        encoder_faults=dict(noise_counts=0.3, garbage_rate=0.02, dropouts=[(6.0, 6.3)]),  # and a 0.3 s silent encoder
        seed=1,
    )
    assert r.truth > 3.0  # the gait walks: the test is about metres, not millimetres of noise
    assert abs(r.error("fused")) < TOLERANCE
    assert abs(r.error("encoder")) < TOLERANCE and abs(r.error("camera")) < 2 * TOLERANCE
    assert 0.02 * r.frames < r.lost_frames < 0.1 * r.frames  # the lost frames were reported, not guessed
    assert r.garbage_lines > 10
