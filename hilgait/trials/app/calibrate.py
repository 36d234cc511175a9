"""The three calibration workflows behind ``hilgait calibrate``: camera intrinsics, the hub (circle, counts, radius), joint offsets."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hilgait.calibration.file import Calibration, load_calibration, save_calibration, update_calibration
from hilgait.calibration.hub import counts_per_lap, fit_circle, marker_observations
from hilgait.calibration.intrinsics import calibrate_camera, read_images
from hilgait.calibration.joints import joint_offsets
from hilgait.errors import UserError
from hilgait.morphology import morphology
from hilgait.robot.camera import VideoSource
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.encoder import HubEncoder
from hilgait.robot.errors import RobotError


def _load(path: str) -> Calibration:
    return load_calibration(path) if Path(path).exists() else Calibration()


def camera(out: str, images: str | None, pattern: tuple[int, int], square: float) -> int:
    """``calibrate camera``: intrinsics from checkerboard images, into the calibration file."""
    if not images:
        raise UserError("calibrate camera needs --images DIR (checkerboard photos; try `hilgait synth checkerboards --out DIR`)")
    if not square > 0:
        raise UserError(f"--square must be > 0 m, got {square}")
    cam, views = calibrate_camera(read_images(images), pattern, square)
    update_calibration(out, camera=cam)
    K = cam.K
    print(f"camera: {views} views, fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} px, "
          f"reprojection error {cam.rms_px:.3f} px -> {out}")
    return 0


def hub(out: str, video: str | None, encoder: str | None, laps: float, radius: float | None, marker_id: int | None, marker_size: float | None) -> int:
    """``calibrate hub``: the marker's circle from a video, counts per lap from the encoder, the path radius."""
    if not video and not encoder and radius is None:
        raise UserError("calibrate hub needs --video FILE, --encoder PORT and/or --radius M")
    if encoder and not laps > 0:  # before the user pushes the robot round
        raise UserError(f"--laps must be > 0, got {laps}")
    cal = _load(out)
    hub_cal, marker = cal.hub, cal.marker
    if radius is not None:
        if not radius > 0:
            raise UserError(f"--radius must be > 0 m, got {radius}")
        hub_cal = replace(hub_cal, path_radius=radius)
    if marker_id is not None:
        marker = replace(marker, id=marker_id)
    if marker_size is not None:
        marker = replace(marker, size=marker_size)
    if video:
        src = VideoSource(video)
        try:
            images = []
            while (frame := src.read()) is not None:
                if frame.image is not None:
                    images.append(frame.image)
        finally:
            src.close()
        marker = fit_circle(*marker_observations(images, cal.require_camera(), marker), marker)
        assert marker.radius is not None and marker.rms is not None and marker.centre is not None  # fit_circle sets them
        print(f"marker circle: radius {marker.radius:.4f} m (camera units), fit residual {1000 * marker.rms:.2f} mm, "
              f"centre ({', '.join(f'{v:.3f}' for v in marker.centre)}) m from {len(images)} frames")
    if encoder:
        with HubEncoder(encoder, counts_per_lap=1.0) as enc:
            start = _raw_count(enc, "Put the robot on the start mark and press Enter")
            end = _raw_count(enc, f"Push the robot forward {laps:g} laps back to the mark and press Enter")
        hub_cal = replace(hub_cal, counts_per_lap=counts_per_lap(start, end, laps))
        print(f"encoder: {hub_cal.counts_per_lap:.1f} counts per lap")
    save_calibration(replace(cal, hub=hub_cal, marker=marker), out)
    print(f"path radius {hub_cal.path_radius} m -> {out}")
    return 0


def _raw_count(enc: HubEncoder, prompt: str) -> int:
    """The encoder's raw uint32 count when the user presses Enter."""
    input(prompt + " ")
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        enc.poll()
        if enc.last_raw_count is not None:
            return enc.last_raw_count
        time.sleep(0.01)
    raise UserError(f"no data from the hub encoder on {enc.port}: check the cable and the board")


def joints(out: str, port: str | None, morphology_name: str, pose_text: str | None) -> int:
    """``calibrate joints``: zero offsets read with the robot held in a known pose (torque off)."""
    if not port:
        raise UserError("calibrate joints needs --port PORT (the servo bus)")
    morph = morphology(morphology_name)
    try:
        pose = None if pose_text is None else np.array([float(v) for v in pose_text.split(",")])
    except ValueError:
        raise UserError(f"--pose {pose_text!r}: comma-separated angles in rad, one per joint ({', '.join(morph.joint_names)})") from None
    if pose is not None and (pose.shape != (len(morph.joint_names),) or not np.isfinite(pose).all()):
        raise UserError(f"--pose {pose_text!r}: need {len(morph.joint_names)} finite angles in rad, one per joint ({', '.join(morph.joint_names)})")
    try:
        robot = DynamixelRobot(port, morph)
        robot.bus.open()  # torque stays off: the robot is held in the known pose by hand or a jig
        try:
            robot.verify()
            measured = np.mean([robot.read().position for _ in range(10)], axis=0)
        finally:
            robot.bus.close()
    except RobotError as exc:
        raise UserError(str(exc)) from None
    offsets = joint_offsets(morph, measured, pose)  # implausible offsets are a UserError
    update_calibration(out, joints=offsets)
    for name, off in zip(offsets.names, offsets.offsets):
        print(f"{name:12s} offset {math.degrees(off):+6.2f} deg")
    print(f"-> {out}")
    return 0
