"""Camera intrinsics from checkerboard images (OpenCV's calibrateCamera), with the reprojection error."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from hilgait.calibration.file import CameraCal
from hilgait.errors import UserError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def board_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    """The inner corners of a ``pattern`` (cols, rows) checkerboard in its own plane, m."""
    cols, rows = pattern
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    return grid


def find_corners(grey: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    ok, corners = cv2.findChessboardCorners(grey, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    return cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3))


def calibrate_camera(images: Iterable[np.ndarray], pattern: tuple[int, int] = (9, 6), square: float = 0.025, min_views: int = 8) -> tuple[CameraCal, int]:
    """Intrinsics from grey checkerboard images; returns the calibration and how many views were usable.

    Fails with a clear error when fewer than ``min_views`` images show the whole
    board (``pattern`` = inner corners, columns x rows).
    """
    obj, img, size = [], [], None
    for grey in images:
        if grey.ndim == 3:
            grey = cv2.cvtColor(grey, cv2.COLOR_BGR2GRAY)
        if size is None:
            size = grey.shape[::-1]
        elif grey.shape[::-1] != size:
            raise UserError(
                f"all calibration images must have the same size; got {grey.shape[::-1]} after {size}",
                "take them all with one camera at one resolution",
            )
        corners = find_corners(grey, pattern)
        if corners is not None:
            obj.append(board_points(pattern, square))
            img.append(corners)
    if len(obj) < min_views:
        raise UserError(
            f"only {len(obj)} images show the whole {pattern[0]}x{pattern[1]} checkerboard; need {min_views}",
            "check --pattern and take more views",
        )
    # k3 fixed at 0: a k3 fitted to views that do not reach the corners of the image overfits wildly.
    assert size is not None  # at least min_views images were read
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=cv2.CALIB_FIX_K3)
    return CameraCal(size[0], size[1], tuple(tuple(float(v) for v in row) for row in K), tuple(float(v) for v in dist.ravel()[:5]), float(rms)), len(obj)


def read_images(directory: str | Path) -> list[np.ndarray]:
    """Every image in ``directory`` (sorted by name), grey."""
    directory = Path(directory)
    if not directory.is_dir():
        what = "is not a directory" if directory.exists() else "does not exist"
        raise UserError(f"image directory {directory} {what}", "give --images DIR, a folder of checkerboard photos")
    paths = sorted(p for p in directory.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise UserError(
            f"no images ({', '.join(IMAGE_SUFFIXES)}) in {directory}",
            "put the checkerboard photos there, or try `hilgait synth checkerboards --out DIR`",
        )
    read = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    unreadable = [p.name for p, img in zip(paths, read) if img is None]
    if unreadable:
        raise UserError(f"cannot read {len(unreadable)} image(s) in {directory}: {', '.join(unreadable[:5])}", "remove or re-save them")
    return [np.asarray(img) for img in read if img is not None]
