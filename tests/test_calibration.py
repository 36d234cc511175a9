"""Calibration: intrinsics and the hub circle recovered from synthetic images; the file validated field by field."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import tomli_w

from hilgait.calibration.file import (
    Calibration,
    CalibrationError,
    CameraCal,
    HubCal,
    JointsCal,
    MarkerCal,
    load_calibration,
    save_calibration,
    update_calibration,
)
from hilgait.calibration.hub import counts_per_lap, fit_circle, marker_observations
from hilgait.calibration.intrinsics import calibrate_camera
from hilgait.calibration.joints import joint_offsets
from hilgait.cli import main
from hilgait.errors import UserError
from hilgait.morphology import morphology
from hilgait.sim_twin.synthetic_camera import Pinhole, SyntheticCamera, checkerboard_images, lap_track, track_truth

PIN = Pinhole()


def test_intrinsics_recovered_from_synthetic_checkerboards() -> None:
    cal, views = calibrate_camera(checkerboard_images(12, seed=3))
    assert views == 12
    K = cal.K
    assert K[0, 0] == pytest.approx(PIN.K[0, 0], rel=0.005) and K[1, 1] == pytest.approx(PIN.K[1, 1], rel=0.005)
    assert K[0, 2] == pytest.approx(320.0, abs=2.0) and K[1, 2] == pytest.approx(240.0, abs=2.0)
    assert abs(cal.dist[0]) < 0.02 and abs(cal.dist[1]) < 0.1 and cal.rms_px < 0.3  # no lens distortion rendered


def test_too_few_board_views_is_a_clear_error() -> None:
    with pytest.raises(UserError, match="checkerboard; need 8"):
        calibrate_camera([np.full((480, 640), 90, np.uint8)] * 3)


def test_hub_circle_recovered_from_synthetic_video() -> None:
    t, yaw, pitch = lap_track(1.1, seed=5)
    frames = [f.image for f in iter(SyntheticCamera(track_truth(t, yaw, pitch), drop=0.0, seed=5).read, None)]
    cam = CameraCal(640, 480, tuple(tuple(r) for r in PIN.K.tolist()), (0.0,) * 5, 0.0)
    m = fit_circle(*marker_observations(frames, cam, MarkerCal()))
    R, tc = PIN.pose
    true_centre = R @ np.array([0.0, 0.0, 0.36]) + tc
    true_normal = R @ np.array([0.0, 0.0, 1.0])  # counter-clockwise from above = positive yaw
    c = np.array(m.centre)
    # Lateral position of the centre (what the angle needs) to 1 % of the radius; depth to PnP's ~3 %.
    assert np.linalg.norm((c / c[2] - true_centre / true_centre[2])[:2]) * true_centre[2] < 0.0055
    assert c[2] == pytest.approx(true_centre[2], rel=0.03)
    assert np.array(m.normal) @ true_normal > math.cos(math.radians(3.0))
    assert m.radius == pytest.approx(0.55 * c[2] / true_centre[2], rel=0.01)
    # Angle 0 points where the marker was in the first frame.
    zero_world = R.T @ np.array(m.zero)
    assert math.atan2(zero_world[1], zero_world[0]) == pytest.approx(yaw[0], abs=0.02)


def test_counts_per_lap_handles_wrap_and_sign() -> None:
    assert counts_per_lap(2**32 - 1000, 3800, 2) == 2400.0
    assert counts_per_lap(5000, 200, 2) == -2400.0
    with pytest.raises(UserError, match="did not change"):
        counts_per_lap(7, 7, 3)


def test_joint_offsets_and_implausible_ones() -> None:
    m = morphology("active")
    measured = np.radians([1.0, -2.0, 0.5, 0.0, 3.0, -1.0])
    cal = joint_offsets(m, measured)
    assert cal.names == m.joint_names and np.allclose(cal.offsets, measured)
    with pytest.raises(UserError, match="right_knee"):
        joint_offsets(m, np.radians([0, 0, 0, 0, 40, 0]))


def test_calibration_file_round_trip_and_field_errors(tmp_path) -> None:
    path = tmp_path / "calibration.toml"
    cam = CameraCal(640, 480, ((450.0, 0.0, 320.0), (0.0, 451.0, 241.0), (0.0, 0.0, 1.0)), (0.01, -0.02, 0.0, 0.0, 0.0), 0.09)
    cal = Calibration(hub=HubCal(0.56, -2400.0), camera=cam, marker=MarkerCal(id=3, centre=(0.0, 0.0, 1.5), normal=(0.0, 0.0, -1.0), zero=(1.0, 0.0, 0.0), radius=0.55, rms=0.002))
    save_calibration(cal, path)
    assert load_calibration(path) == cal
    update_calibration(path, hub=HubCal(0.55, 2000.0))
    again = load_calibration(path)
    assert again.hub.counts_per_lap == 2000.0 and again.camera == cam

    def broken(old: str, new: str) -> str:
        path.write_text(path.read_text().replace(old, new))
        with pytest.raises(CalibrationError) as exc:
            load_calibration(path)
        save_calibration(again, path)
        return str(exc.value)

    assert "[hub].path_radius" in broken("path_radius = 0.55", "path_radius = -1.0")
    def broken_value(section: str, key: str, value: object) -> str:
        doc = tomllib.loads(path.read_text())
        doc[section][key] = value
        path.write_text(tomli_w.dumps(doc))
        with pytest.raises(CalibrationError) as exc:
            load_calibration(path)
        save_calibration(again, path)
        return str(exc.value)

    assert "[camera].matrix" in broken_value("camera", "matrix", [[-450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]])
    assert "[marker].normal" in broken_value("marker", "normal", [0.0, 0.0, -2.0])
    assert "[marker].dictionary" in broken('dictionary = "DICT_4X4_50"', 'dictionary = "DICT_NOPE"')
    assert "version must be 1" in broken("version = 1", "version = 7")
    assert "[camera].colour" in broken("[camera]", "[camera]\ncolour = 3")
    assert "not valid TOML" in broken("[camera]", "[camera")
    with pytest.raises(CalibrationError, match="does not exist"):
        load_calibration(tmp_path / "nope.toml")
    with pytest.raises(CalibrationError, match="calibrate camera"):
        Calibration().require_camera()


def test_cli_synth_then_calibrate_camera_and_hub(tmp_path, capsys) -> None:
    out = tmp_path / "calibration.toml"
    assert main(["synth", "checkerboards", "--out", str(tmp_path / "boards"), "--count", "10"]) == 0
    assert main(["calibrate", "camera", "--images", str(tmp_path / "boards"), "--out", str(out)]) == 0
    assert main(["synth", "video", "--out", str(tmp_path / "video"), "--laps", "1.1"]) == 0
    assert main(["calibrate", "hub", "--video", str(tmp_path / "video" / "hub.avi"), "--radius", "0.55", "--out", str(out)]) == 0
    cal = load_calibration(out)
    assert cal.camera.K[0, 0] == pytest.approx(450.0, rel=0.01)
    assert cal.marker.radius == pytest.approx(0.55, rel=0.05) and cal.hub.path_radius == 0.55
    assert "reprojection" in capsys.readouterr().out
    trace = tmp_path / "trace.csv"
    assert main(["track", "--video", str(tmp_path / "video" / "hub.avi"), "--calibration", str(out), "--out", str(trace)]) == 0
    truth = np.loadtxt(tmp_path / "video" / "truth.csv", delimiter=",", skiprows=1)
    rows = np.loadtxt(trace, delimiter=",", skiprows=1)
    walked = 0.55 * (truth[-1, 1] - truth[0, 1])
    assert rows[-1, 1] == pytest.approx(walked, rel=0.02)  # the trace starts at the first tracked frame
    assert main(["calibrate", "hub", "--video", str(tmp_path / "missing.avi"), "--out", str(tmp_path / "other.toml")]) == 2


def test_calibration_is_written_atomically_with_a_backup_and_any_string(tmp_path):
    path = tmp_path / "calibration.toml"
    save_calibration(Calibration(hub=HubCal(counts_per_lap=1000.0)), path)
    save_calibration(Calibration(hub=HubCal(counts_per_lap=2000.0)), path)
    assert load_calibration(path).hub.counts_per_lap == 2000.0
    assert load_calibration(tmp_path / "calibration.toml.bak").hub.counts_per_lap == 1000.0  # the previous file, kept
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind
    joints = JointsCal(morphology="static", names=("a\nb", 'c"d'), offsets=(0.0, 0.1))  # a string the old writer could not write
    save_calibration(Calibration(joints=joints), path)
    assert load_calibration(path).joints == joints


def test_the_rehearsals_generated_calibration_keeps_no_backup(tmp_path):
    """virtual-bus --link writes its calibration anew each run: a .bak of it would be clutter, not a user's file kept."""
    path = tmp_path / "calibration.toml"
    for counts in (2400.0, 2400.0):
        save_calibration(Calibration(hub=HubCal(counts_per_lap=counts)), path, backup=False)
    assert load_calibration(path).hub.counts_per_lap == 2400.0 and not (tmp_path / "calibration.toml.bak").exists()
