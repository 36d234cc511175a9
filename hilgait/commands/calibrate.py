"""``hilgait calibrate camera|hub|joints``: measure the rig and write the calibration file."""

from __future__ import annotations

import argparse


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
    from hilgait.trials.app import calibrate as workflow

    if args.what == "camera":
        return workflow.camera(args.out, args.images, args.pattern, args.square)
    if args.what == "hub":
        return workflow.hub(args.out, args.video, args.encoder, args.laps, args.radius, args.marker_id, args.marker_size)
    return workflow.joints(args.out, args.port, args.morphology, args.pose)
