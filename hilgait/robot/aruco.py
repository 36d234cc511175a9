"""ArUco marker helpers shared by the live tracker and the hub calibration: detection and the marker's centre."""

from __future__ import annotations

import cv2
import numpy as np


def marker_centre(corners: np.ndarray) -> np.ndarray:
    """Intersection of the diagonals 0-2 and 1-3 of a 4x2 quad (the projected centre of a square)."""
    p0, p1, p2, p3 = np.asarray(corners, dtype=float).reshape(4, 2)
    d1, d2 = p2 - p0, p3 - p1
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        return (p0 + p1 + p2 + p3) / 4
    s = ((p1[0] - p0[0]) * d2[1] - (p1[1] - p0[1]) * d2[0]) / den
    return p0 + s * d1


def aruco_detector(dictionary: str, min_perimeter_rate: float | None = None) -> cv2.aruco.ArucoDetector:
    """The detector with sub-pixel corners; ``min_perimeter_rate`` (of the image's larger side) skips smaller candidates.

    OpenCV's default (0.03) lets every speck of a textured floor become a candidate to decode (~40 in a 100 px
    window): a caller that knows how large the marker is (the tracker's window around its last corners) says so.
    """
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    if min_perimeter_rate is not None:
        params.minMarkerPerimeterRate = min_perimeter_rate
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)


def detect_marker(detector: cv2.aruco.ArucoDetector, grey: np.ndarray, marker_id: int) -> np.ndarray | None:
    """The 4x2 corners of ``marker_id`` in ``grey``, or None."""
    corners, ids, _ = detector.detectMarkers(grey)
    if ids is None:
        return None
    for c, i in zip(corners, ids.ravel()):
        if int(i) == marker_id:
            return c.reshape(4, 2)
    return None
