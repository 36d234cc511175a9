"""``hilgait track``: fused hub distance and speed over time, from a video or camera and/or the encoder."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="print and save the fused hub distance and speed over time")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--video", help="a video file of the rig")
    src.add_argument("--camera", type=int, help="a camera device index")
    p.add_argument("--encoder", help="serial port of the hub encoder")
    p.add_argument("--calibration", required=True, help="calibration file (see `hilgait calibrate`)")
    p.add_argument("--out", help="write a CSV trace here (t, arc, speed, sigma_arc, sigma_speed)")
    p.add_argument("--plot", help="save a plot of distance and speed to this image file")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (live sources)")
    p.add_argument("--rate", type=float, default=10.0, help="estimates per second (default 10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.track import track

    return track(args.calibration, args.video, args.camera, args.encoder, args.out, args.plot, args.duration, args.rate)
