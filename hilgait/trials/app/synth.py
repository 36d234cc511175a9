"""``hilgait synth``: synthetic camera data to try calibration end to end (checkerboard images, a hub video and its truth)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hilgait.errors import UserError
from hilgait.sim_twin.synthetic_camera import checkerboard_images, lap_track, write_video


def synth(what: str, out: Path, count: int, laps: float, speed: float, fps: float, drop: float, seed: int) -> int:
    """Write ``count`` checkerboards, or a video of ``laps`` at ``speed`` m/s with ``drop`` of its frames black, into ``out``."""
    if what == "checkerboards" and count < 1:
        raise UserError(f"--count {count}: write at least 1 image")
    if what == "video" and not (laps > 0 and speed > 0 and fps > 0 and 0 <= drop < 1):
        raise UserError("need --laps > 0, --speed > 0, --fps > 0 and 0 <= --drop < 1")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file of that name, no permission, ...
        raise UserError(f"--out {out}: cannot make the directory ({exc.strerror})", "give a directory you may write to") from None
    if what == "checkerboards":
        for i, img in enumerate(checkerboard_images(count, seed=seed)):
            cv2.imwrite(str(out / f"board_{i:03d}.png"), img)
        print(f"wrote {count} images of a 9x6 checkerboard (25 mm squares) to {out}")
        return 0
    t, yaw, pitch = lap_track(laps, speed, fps, seed=seed)
    n = write_video(out / "hub.avi", t, yaw, pitch, fps=fps, drop=drop, seed=seed)
    np.savetxt(out / "truth.csv", np.column_stack([t, yaw, pitch]), delimiter=",", header="t_s,yaw_rad,pitch_rad", comments="")
    print(f"wrote {n} frames ({laps} laps at {speed} m/s) to {out / 'hub.avi'}, ground truth in {out / 'truth.csv'}")
    return 0
