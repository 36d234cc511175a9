"""``hilgait synth video|checkerboards --out DIR``: synthetic camera data, to try calibration end to end."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="write a synthetic hub video or checkerboard images (to try calibration)")
    p.add_argument("what", choices=["video", "checkerboards"])
    p.add_argument("--out", required=True, help="directory to write into (created)")
    p.add_argument("--count", type=int, default=15, help="checkerboard images (default 15)")
    p.add_argument("--laps", type=float, default=2.0, help="video: laps walked (default 2)")
    p.add_argument("--speed", type=float, default=0.5, help="video: walking speed, m/s (default 0.5)")
    p.add_argument("--fps", type=float, default=30.0, help="video: frame rate (default 30)")
    p.add_argument("--drop", type=float, default=0.05, help="video: fraction of frames dropped (written black; default 0.05)")
    p.add_argument("--seed", type=int, default=0, help="noise and dropped frames' seed (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.synth import synth

    return synth(args.what, Path(args.out), args.count, args.laps, args.speed, args.fps, args.drop, args.seed)
