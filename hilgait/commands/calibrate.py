"""``hilgait calibrate camera|hub|joints``: measure the rig and write the calibration file."""

from __future__ import annotations

import argparse
import math

from hilgait.errors import UserError


def _pattern(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"pattern must look like 9x6 (inner corners), got {text!r}") from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"pattern needs at least 2x2 inner corners, got {text!r}")
    return cols, rows


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate the camera, the hub (marker circle, encoder, radius) or joint offsets")
    p.add_argument("what", choices=["camera", "hub", "joints"])
    p.add_argument("--out", default="calibration.toml", help="calibration file to update (default calibration.toml)")
    p.add_argument("--images", help="camera: directory of checkerboard images")
    p.add_argument("--pattern", type=_pattern, default=(9, 6), help="camera: inner corners, columns x rows (default 9x6)")
    p.add_argument("--square", type=float, default=0.025, help="camera: square side, m (default 0.025)")
    p.add_argument("--video", help="hub: video of the robot walking at least half a lap")
    p.add_argument("--encoder", help="hub: serial port of the hub encoder (counts per lap, interactive)")
    p.add_argument("--laps", type=float, default=3.0, help="hub: laps to push the robot for counts per lap (default 3)")
    p.add_argument("--radius", type=float, default=None, help="hub: path radius, m (default: keep, else 0.55)")
    p.add_argument("--marker-id", type=int, default=None, help="hub: ArUco id on the body (default: keep, else 0)")
    p.add_argument("--marker-size", type=float, default=None, help="hub: marker black square side, m (default: keep, else 0.10)")
    p.add_argument("--port", help="joints: servo bus port")
    p.add_argument("--morphology", default="active", help="joints: nofoot, static or active (default active)")
    p.add_argument("--pose", help="joints: known pose, comma-separated rad (default all 0: legs straight, feet square)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return {"camera": _camera, "hub": _hub, "joints": _joints}[args.what](args)


def _load(path: str):
    from pathlib import Path

    from hilgait.calibration.file import Calibration, load_calibration

    return load_calibration(path) if Path(path).exists() else Calibration()


def _camera(args: argparse.Namespace) -> int:
    from hilgait.calibration.file import update_calibration
    from hilgait.calibration.intrinsics import calibrate_camera, read_images

    if not args.images:
        raise UserError("calibrate camera needs --images DIR (checkerboard photos; try `hilgait synth checkerboards --out DIR`)")
    if not args.square > 0:
        raise UserError(f"--square must be > 0 m, got {args.square}")
    cam, views = calibrate_camera(read_images(args.images), args.pattern, args.square)
    update_calibration(args.out, camera=cam)
    K = cam.K
    print(f"camera: {views} views, fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f} px, "
          f"reprojection error {cam.rms_px:.3f} px -> {args.out}")
    return 0


def _hub(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from hilgait.calibration.file import save_calibration

    if not args.video and not args.encoder and args.radius is None:
        raise UserError("calibrate hub needs --video FILE, --encoder PORT and/or --radius M")
    if args.encoder and not args.laps > 0:  # before the user pushes the robot round
        raise UserError(f"--laps must be > 0, got {args.laps}")
    cal = _load(args.out)
    hub, marker = cal.hub, cal.marker
    if args.radius is not None:
        if not args.radius > 0:
            raise UserError(f"--radius must be > 0 m, got {args.radius}")
        hub = replace(hub, path_radius=args.radius)
    marker = replace(marker, **{k: v for k, v in (("id", args.marker_id), ("size", args.marker_size)) if v is not None})
    if args.video:
        from hilgait.calibration.hub import fit_circle, marker_observations
        from hilgait.robot.camera import VideoSource

        src = VideoSource(args.video)
        try:
            images = []
            while (frame := src.read()) is not None:
                if frame.image is not None:
                    images.append(frame.image)
        finally:
            src.close()
        marker = fit_circle(*marker_observations(images, cal.require_camera(), marker), marker)
        print(f"marker circle: radius {marker.radius:.4f} m (camera units), fit residual {1000 * marker.rms:.2f} mm, "
              f"centre ({', '.join(f'{v:.3f}' for v in marker.centre)}) m from {len(images)} frames")
    if args.encoder:
        from hilgait.calibration.hub import counts_per_lap
        from hilgait.robot.encoder import HubEncoder

        with HubEncoder(args.encoder, counts_per_lap=1.0) as enc:
            start = _raw_count(enc, "Put the robot on the start mark and press Enter")
            end = _raw_count(enc, f"Push the robot forward {args.laps:g} laps back to the mark and press Enter")
        hub = replace(hub, counts_per_lap=counts_per_lap(start, end, args.laps))
        print(f"encoder: {hub.counts_per_lap:.1f} counts per lap")
    save_calibration(replace(cal, hub=hub, marker=marker), args.out)
    print(f"path radius {hub.path_radius} m -> {args.out}")
    return 0


def _raw_count(enc, prompt: str) -> int:
    """The encoder's raw uint32 count when the user presses Enter."""
    import time

    input(prompt + " ")
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        enc.poll()
        if enc._last_raw is not None:
            return enc._last_raw[1]
        time.sleep(0.01)
    raise UserError(f"no data from the hub encoder on {enc.port}: check the cable and the board")


def _joints(args: argparse.Namespace) -> int:
    import numpy as np

    from hilgait.calibration.file import update_calibration
    from hilgait.calibration.joints import joint_offsets
    from hilgait.morphology import morphology

    if not args.port:
        raise UserError("calibrate joints needs --port PORT (the servo bus)")
    morph = morphology(args.morphology)
    try:
        pose = None if args.pose is None else np.array([float(v) for v in args.pose.split(",")])
    except ValueError:
        raise UserError(f"--pose {args.pose!r}: comma-separated angles in rad, one per joint ({', '.join(morph.joint_names)})") from None
    if pose is not None and (pose.shape != (len(morph.joint_names),) or not np.isfinite(pose).all()):
        raise UserError(f"--pose {args.pose!r}: need {len(morph.joint_names)} finite angles in rad, one per joint ({', '.join(morph.joint_names)})")
    try:
        from hilgait.robot.dynamixel import DynamixelRobot
    except ImportError as exc:
        raise UserError(f"the AX-18 driver is not available ({exc})") from None
    from hilgait.robot.faults import RobotError

    try:
        robot = DynamixelRobot(args.port, morph)
        robot.bus.open()  # torque stays off: the robot is held in the known pose by hand or a jig
        try:
            robot.verify()
            measured = np.mean([robot.read().position for _ in range(10)], axis=0)
        finally:
            robot.bus.close()
    except RobotError as exc:
        raise UserError(str(exc)) from None
    joints = joint_offsets(morph, measured, pose)  # implausible offsets are a UserError
    update_calibration(args.out, joints=joints)
    for name, off in zip(joints.names, joints.offsets):
        print(f"{name:12s} offset {math.degrees(off):+6.2f} deg")
    print(f"-> {args.out}")
    return 0
