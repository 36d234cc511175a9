"""Hub calibration: the marker's circle in the camera frame (from a video), encoder counts per lap.

Circle: every frame's marker pose (solvePnP, SOLVEPNP_IPPE_SQUARE) gives its
centre in 3-D; the plane of the circle is the least-squares plane of those
centres (SVD); each frame's centre pixel, undistorted, is re-intersected with
that plane (lateral precision of the pixel, not PnP's depth) and a circle is
fitted in the plane (Kasa: x^2 + y^2 = 2 a x + 2 b y + c, r^2 = c + a^2 + b^2).
Limitation: PnP's depth noise tilts that plane by ~1 degree on a 30-px marker,
which shows as a once-per-lap angle error of up to ~10 mrad (~5 mm of arc; it
cancels over whole laps). Refining the tilt by circularity does not help (a
tilt changes the intersections' shape only to second order); estimating the
plane from the image ellipse (a conic) is the known fix, not done yet.
The normal is signed so that the walk in the video turns positively, and angle
0 is the first frame's direction.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from hilgait.calibration.file import CameraCal, MarkerCal
from hilgait.errors import UserError
from hilgait.robot.aruco import aruco_detector, detect_marker, marker_centre
from hilgait.robot.encoder import wrap_delta


def marker_observations(frames: Iterable[np.ndarray], camera: CameraCal, marker: MarkerCal) -> tuple[np.ndarray, np.ndarray]:
    """(N x 3 marker centres from PnP in the camera frame, N x 2 undistorted normalized centre points)."""
    detector = aruco_detector(marker.dictionary)
    h = marker.size / 2
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
    K, dist = camera.K, camera.dist
    centres, rays = [], []
    for image in frames:
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        corners = detect_marker(detector, grey, marker.id)
        if corners is None:
            continue
        ok, _, tvec = cv2.solvePnP(obj, corners.astype(np.float64), K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            continue
        centres.append(tvec.ravel())
        rays.append(cv2.undistortPoints(marker_centre(corners).reshape(1, 1, 2), K, dist).reshape(2))
    return np.array(centres).reshape(-1, 3), np.array(rays).reshape(-1, 2)


def fit_circle(centres: np.ndarray, rays: np.ndarray, marker: MarkerCal = MarkerCal(), min_points: int = 30) -> MarkerCal:
    """The marker circle from observations in time order (see the module docstring)."""
    if len(centres) < min_points:
        raise UserError(
            f"the marker was found in only {len(centres)} frames; need {min_points}",
            "is the marker id/dictionary right (--marker-id) and in view?",
        )
    mean = centres.mean(axis=0)
    _, s, vt = np.linalg.svd(centres - mean)
    if s[1] < 0.2 * s[0]:
        raise UserError("the marker barely moved in the video", "walk or push the robot at least half a lap")
    d = np.column_stack([rays, np.ones(len(rays))])

    def circle_in_plane(normal: np.ndarray) -> tuple:
        pts = d * ((normal @ mean) / (d @ normal))[:, None]  # ray-plane intersections
        e1 = np.cross(normal, [0.0, 1.0, 0.0]) if abs(normal[1]) < 0.9 else np.cross(normal, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(normal, e1)
        x, y = (pts - mean) @ e1, (pts - mean) @ e2
        A = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
        (a, b, c), *_ = np.linalg.lstsq(A, x**2 + y**2, rcond=None)
        radius = math.sqrt(max(c + a * a + b * b, 1e-12))
        return pts, mean + a * e1 + b * e2, radius, (np.hypot(x - a, y - b) - radius) / radius, np.arctan2(y - b, x - a)

    normal = vt[2] / np.linalg.norm(vt[2])
    pts, centre, radius, resid, ang = circle_in_plane(normal)
    rms = float(np.sqrt(np.mean(resid**2)) * radius)
    ang = np.unwrap(ang)
    if ang[-1] < ang[0]:
        normal = -normal
    zero = (pts[0] - centre) - ((pts[0] - centre) @ normal) * normal
    zero /= np.linalg.norm(zero)
    return MarkerCal(
        dictionary=marker.dictionary, id=marker.id, size=marker.size,
        centre=tuple(float(v) for v in centre), normal=tuple(float(v) for v in normal), zero=tuple(float(v) for v in zero),
        radius=float(radius), rms=rms,
    )


def counts_per_lap(count_start: int, count_end: int, laps: float) -> float:
    """Encoder counts per forward lap from raw uint32 counts at two marks ``laps`` laps apart (signed)."""
    if not laps > 0:
        raise UserError(f"laps must be > 0, got {laps}")  # --laps
    cpl = wrap_delta(count_end, count_start) / laps
    if abs(cpl) < 1:
        raise UserError("the encoder count did not change over the laps", "is the encoder coupled to the hub?")
    return cpl
