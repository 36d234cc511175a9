"""Odometry benchmark: tracker frames per second at 640x480 on one core, and distance error per odometer.

Run: .venv/bin/python benchmarks/odometry.py [--trials N]. Prints numbers; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from hilgait.robot.camera import MarkerTracker, aruco_detector, detect_marker  # noqa: E402
from hilgait.sim_twin.odometry_trial import odometry_trial, synthetic_calibration  # noqa: E402
from hilgait.sim_twin.synthetic_camera import SyntheticCamera, lap_track, track_truth  # noqa: E402


def tracker_fps(n_laps: float = 1.0) -> dict[str, float]:
    cv2.setNumThreads(1)
    cal = synthetic_calibration()
    t, yaw, pitch = lap_track(n_laps, seed=7)
    frames = [f for f in iter(SyntheticCamera(track_truth(t, yaw, pitch), drop=0.0, seed=7).read, None)]
    det = aruco_detector("DICT_4X4_50")
    out = {}
    t0 = time.perf_counter()
    for f in frames:
        detect_marker(det, f.image, 0)
    out["full-frame detection only"] = len(frames) / (time.perf_counter() - t0)
    for name, roi in (("whole tracker, ROI search", 3.0), ("whole tracker, full frame", 1e9)):
        tr = MarkerTracker(*cal, roi_scale=roi)
        t0 = time.perf_counter()
        for f in frames:
            tr.track(f)
        out[name] = len(frames) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    cam = SyntheticCamera(track_truth(t, yaw, pitch), drop=0.0, seed=8)
    n = sum(1 for _ in iter(cam.read, None))
    out["synthetic rendering"] = n / (time.perf_counter() - t0)
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=3)
    args = p.parse_args()
    print("tracker, 640x480 grey, one core (frames/s):")
    for k, v in tracker_fps().items():
        print(f"  {k:28s} {v:8.1f}")
    faults = dict(noise_counts=0.3, garbage_rate=0.02, dropouts=[(6.0, 6.3)])
    print("distance over a 12-period trial (active, default genome), 5 % frames dropped, 30 fps camera,")
    print("encoder 2400 counts/lap at 250 Hz, 0.3 count noise, 2 % garbage lines, a 0.3 s dropout:")
    cal = synthetic_calibration()
    errs: dict[str, list[float]] = {}
    for seed in range(args.trials):
        t0 = time.perf_counter()
        r = odometry_trial("active", drop=0.05, encoder_faults=faults, seed=seed, calibration=cal)
        wall = time.perf_counter() - t0
        for k in r.distance:
            errs.setdefault(k, []).append(r.error(k))
        print(f"  seed {seed}: truth {r.truth:.4f} m, " + ", ".join(f"{k} {100 * r.error(k):+.4f} %" for k in r.distance)
              + f"  ({r.lost_frames}/{r.frames} frames lost, {wall:.1f} s wall)")
    for k, e in errs.items():
        e = np.abs(e)
        print(f"  {k:8s} |error| mean {100 * e.mean():.4f} %  max {100 * e.max():.4f} %")


if __name__ == "__main__":
    main()
