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
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from hilgait.errors import UserError
    from hilgait.sim_twin.synthetic_camera import checkerboard_images, lap_track, write_video

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file of that name, no permission, ...
        raise UserError(f"--out {out}: cannot make the directory ({exc.strerror})", "give a directory you may write to") from None
    if args.what == "checkerboards":
        if args.count < 1:
            raise UserError(f"--count {args.count}: write at least 1 image")
        for i, img in enumerate(checkerboard_images(args.count, seed=args.seed)):
            cv2.imwrite(str(out / f"board_{i:03d}.png"), img)
        print(f"wrote {args.count} images of a 9x6 checkerboard (25 mm squares) to {out}")
        return 0
    if not (args.laps > 0 and args.speed > 0 and args.fps > 0 and 0 <= args.drop < 1):
        raise UserError("need --laps > 0, --speed > 0, --fps > 0 and 0 <= --drop < 1")
    t, yaw, pitch = lap_track(args.laps, args.speed, args.fps, seed=args.seed)
    n = write_video(out / "hub.avi", t, yaw, pitch, fps=args.fps, drop=args.drop, seed=args.seed)
    np.savetxt(out / "truth.csv", np.column_stack([t, yaw, pitch]), delimiter=",", header="t_s,yaw_rad,pitch_rad", comments="")
    print(f"wrote {n} frames ({args.laps} laps at {args.speed} m/s) to {out / 'hub.avi'}, ground truth in {out / 'truth.csv'}")
    return 0
