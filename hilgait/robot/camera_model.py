"""What the camera tracker needs to know, as data: the camera's intrinsics and the hub marker's geometry.

These are the calibration file's ``[camera]`` and ``[marker]`` sections
(``hilgait.calibration`` fits, validates and stores them); they live here so
the tracker reads them without depending on the calibration logic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraCal:
    width: int
    height: int
    matrix: tuple[tuple[float, ...], ...]  # 3x3 intrinsics, px
    distortion: tuple[float, ...]  # OpenCV k1 k2 p1 p2 k3
    rms_px: float  # reprojection error of the checkerboard fit
    latency: float = 0.0  # s, exposure to frame delivery (live cameras)

    @property
    def K(self) -> np.ndarray:
        return np.array(self.matrix, dtype=float)

    @property
    def dist(self) -> np.ndarray:
        return np.array(self.distortion, dtype=float)


@dataclass(frozen=True)
class MarkerCal:
    dictionary: str = "DICT_4X4_50"
    id: int = 0
    size: float = 0.10  # m, black square side
    centre: tuple[float, ...] | None = None  # m, circle centre in the camera frame
    normal: tuple[float, ...] | None = None  # unit hub axis; forward walking turns positively about it
    zero: tuple[float, ...] | None = None  # unit, in the circle plane: direction of angle 0
    radius: float | None = None  # m, the marker's circle radius
    rms: float | None = None  # m, radial residual of the circle fit
