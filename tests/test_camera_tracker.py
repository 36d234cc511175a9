"""The ArUco camera tracker on synthetic frames: angle accuracy, lost frames reported, confidence, video files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilgait.calibration.file import CameraCal, MarkerCal
from hilgait.calibration.hub import fit_circle, marker_observations
from hilgait.errors import UserError
from hilgait.robot.camera import CameraFeed, Frame, MarkerTracker, VideoSource, marker_centre
from hilgait.sim_twin.synthetic_camera import Pinhole, SyntheticCamera, lap_track, track_truth, write_video

PIN = Pinhole()
CAM = CameraCal(640, 480, tuple(tuple(r) for r in PIN.K.tolist()), (0.0,) * 5, 0.0)


@pytest.fixture(scope="module")
def circle() -> MarkerCal:
    t, yaw, pitch = lap_track(1.1, seed=1)
    cam = SyntheticCamera(track_truth(t, yaw, pitch), drop=0.0, seed=1)
    frames = [f.image for f in iter(cam.read, None)]
    return fit_circle(*marker_observations(frames, CAM, MarkerCal()))


def test_marker_centre_is_the_diagonals_intersection() -> None:
    quad = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 2.0], [1.0, 2.0]])  # a trapezoid: not the corner mean
    c = marker_centre(quad)
    cross = lambda u, v: u[0] * v[1] - u[1] * v[0]  # noqa: E731
    assert cross(quad[2] - quad[0], c - quad[0]) == pytest.approx(0.0, abs=1e-12)
    assert cross(quad[3] - quad[1], c - quad[1]) == pytest.approx(0.0, abs=1e-12)


def test_tracker_follows_the_hub_angle_and_reports_lost_frames(circle: MarkerCal) -> None:
    t, yaw, pitch = lap_track(1.5, seed=4)
    cam = SyntheticCamera(track_truth(t, yaw, pitch), drop=0.05, seed=4)
    tracker = MarkerTracker(CAM, circle)
    tracks = [tracker.track(f) for f in iter(cam.read, None)]
    lost = [tr for tr in tracks if tr.lost]
    assert 0.02 * len(tracks) < len(lost) < 0.09 * len(tracks)
    assert all(tr.reason == "no frame" and math.isnan(tr.angle) for tr in lost)
    ok = np.array([not tr.lost for tr in tracks])
    a = np.unwrap([tr.angle for tr in tracks if not tr.lost])
    err = (a - a[0]) - (yaw[ok] - yaw[ok][0])
    assert np.abs(err).max() < 0.03  # rad: < 17 mm of arc anywhere (a once-per-lap error from the circle plane)
    assert np.mean([tr.confidence for tr in tracks if not tr.lost]) > 0.8
    sig = np.array([tr.sigma for tr in tracks if not tr.lost])
    assert (sig > 0).all() and np.median(sig) < 0.005


def test_frame_without_marker_is_lost_not_guessed(circle: MarkerCal) -> None:
    tracker = MarkerTracker(CAM, circle)
    blank = np.full((480, 640), 100, np.uint8)
    tr = tracker.track(Frame(1.0, blank))
    assert tr.lost and tr.reason == "no marker" and tr.confidence == 0.0 and math.isnan(tr.angle)


def test_marker_off_its_circle_has_low_confidence(circle: MarkerCal) -> None:
    # The marker 25 % further out than the calibrated circle: not the robot's marker position.
    from dataclasses import replace

    small = replace(circle, radius=circle.radius * 0.75)
    tracker = MarkerTracker(CAM, small)
    cam = SyntheticCamera(track_truth(np.array([0.0]), np.array([0.3])), drop=0.0)
    tr = tracker.track(cam.read())
    assert tr.lost and tr.reason == "off circle" and tr.confidence < 0.2


def test_video_file_round_trip_through_feed(tmp_path, circle: MarkerCal) -> None:
    t, yaw, pitch = lap_track(0.3, fps=30.0, seed=2)
    path = tmp_path / "walk.avi"
    n = write_video(path, t, yaw, pitch, fps=30.0, drop=0.0, seed=2)
    src = VideoSource(str(path))
    feed = CameraFeed(MarkerTracker(CAM, circle), src)
    while feed.step() is not None:
        pass
    ms = feed.poll()
    assert feed.frames == n and len(ms) >= n - 2
    assert ms[-1].t == pytest.approx(t[-1], abs=1e-3)
    a = np.unwrap([m.angle for m in ms])
    assert a[-1] - a[0] == pytest.approx(yaw[-1] - yaw[0], abs=0.01)


def test_unopenable_video_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(UserError, match="cannot open video file"):
        VideoSource(str(tmp_path / "missing.avi"))
