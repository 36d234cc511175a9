"""Synthetic camera frames of the rig: the ArUco marker at the twin's pose, projected through a pinhole camera.

Fast by construction: the marker (with its white quiet zone) is a texture
warped into the frame with ``cv2.warpPerspective`` onto a fixed floor image,
only inside its bounding box; then exposure gain, blur and sensor noise; a
frame is dropped with probability ``drop``. World frame: z up along the hub
axis, the hub at the origin; the body (marker centre) is at radius ``r`` and
height ``h`` + r sin(pitch), the robot walking counter-clockwise seen from
above for positive yaw. The default camera hangs 1.9 m above the floor,
slightly off the hub axis, looking at the hub.

Also: ``checkerboard_images`` (calibration targets at random poses) and
``write_video`` (a synthetic recording for ``hilgait calibrate hub``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from hilgait.errors import UserError
from hilgait.robot.camera import Frame

Truth = Callable[[], "tuple[float, float, float] | None"]


def look_at(centre: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 1.0, 0.0])) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R, t) for a camera at ``centre`` looking at ``target`` (x right, y down, z forward)."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


@dataclass(frozen=True)
class Pinhole:
    K: np.ndarray = field(default_factory=lambda: np.array([[450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]]))
    size: tuple[int, int] = (640, 480)  # width, height
    centre: tuple[float, float, float] = (0.03, -0.02, 1.9)  # m, camera position in the world
    target: tuple[float, float, float] = (0.0, 0.0, 0.36)

    @property
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        return look_at(np.array(self.centre), np.array(self.target))

    def project(self, pts: np.ndarray) -> np.ndarray:
        """Nx3 world points -> Nx2 pixels (no distortion)."""
        R, t = self.pose
        c = (R @ pts.T).T + t
        uv = (self.K @ c.T).T
        return uv[:, :2] / uv[:, 2:3]


@dataclass(frozen=True)
class Scene:
    radius: float = 0.55  # m, marker circle radius (the path radius)
    height: float = 0.36  # m, marker above the floor with the beam level
    marker_size: float = 0.10  # m, the black square
    dictionary: str = "DICT_4X4_50"
    marker_id: int = 0


def _marker_texture(scene: Scene, cell_px: int = 12) -> tuple[np.ndarray, float]:
    """The marker with a one-cell white margin, and the texture's physical side (m)."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, scene.dictionary))
    cells = d.markerSize + 2  # bits + black border
    img = cv2.aruco.generateImageMarker(d, scene.marker_id, cells * cell_px, borderBits=1)
    img = cv2.copyMakeBorder(img, cell_px, cell_px, cell_px, cell_px, cv2.BORDER_CONSTANT, value=255)
    return img, scene.marker_size * (cells + 2) / cells


def marker_corners_world(scene: Scene, yaw: float, pitch: float, side: float) -> np.ndarray:
    """4x3 world corners of a square of ``side`` centred on the marker (texture order: TL, TR, BR, BL).

    The marker's normal is cos(pitch) z - sin(pitch) radial; its texture rows run along ey = tangent x normal
    = (cos yaw cos pitch, sin yaw cos pitch, sin pitch), so tangent x ey = -normal: it reads right way up from above.
    Scalar arithmetic: this runs for every frame."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    h = side / 2
    cx, cyy, cz = scene.radius * cp * cy, scene.radius * cp * sy, scene.height + scene.radius * sp  # the centre
    tx, ty = -h * sy, h * cy  # half a side along the tangent (forward)
    ex, ey, ez = h * cy * cp, h * sy * cp, h * sp  # half a side along the texture's rows
    return np.array([[cx + a * tx + b * ex, cyy + a * ty + b * ey, cz + b * ez] for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def floor_image(size: tuple[int, int], seed: int = 0) -> np.ndarray:
    """A textured grey floor: low-frequency shading plus blotches (gives the detector something to reject)."""
    rng = np.random.default_rng(seed)
    w, h = size
    small = rng.normal(0.0, 1.0, (h // 40 + 2, w // 40 + 2)).astype(np.float32)
    shade = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) * 12.0
    blotch = cv2.GaussianBlur(rng.normal(0.0, 25.0, (h, w)).astype(np.float32), (0, 0), 3.0)
    return np.clip(105.0 + shade + blotch, 0, 255).astype(np.uint8)


class SyntheticCamera:
    """A ``FrameSource``: each ``read`` renders the marker at ``truth()`` = (t, yaw, pitch), or None = end.

    Effects (all seeded): Gaussian sensor noise ``noise`` (grey levels), Gaussian
    blur ``blur`` (px), exposure gain drifting by ``exposure`` (log-normal random
    walk per frame, with an occasional step as auto-exposure reacts), and frames
    dropped with probability ``drop`` (returned as ``Frame(t, None)``).
    """

    def __init__(
        self, truth: Truth, camera: Pinhole = Pinhole(), scene: Scene = Scene(), noise: float = 3.0, blur: float = 0.7, exposure: float = 0.02,
        drop: float = 0.05, seed: int = 0,
    ) -> None:
        self.truth, self.camera, self.scene = truth, camera, scene
        self.noise, self.blur, self.exposure, self.drop = noise, blur, exposure, drop
        self._rng = np.random.default_rng(seed)
        self._texture, self._side = _marker_texture(scene)
        self._floor = floor_image(camera.size, seed)
        self._gain = 1.0
        n = self._texture.shape[0]
        # Pixel centres are at integer coordinates: the texture spans [-0.5, n - 0.5].
        self._tex_corners = np.array([[0, 0], [n, 0], [n, n], [0, n]], dtype=np.float32) - 0.5
        # Sensor noise from this camera's own seeded stream (not OpenCV's process-wide RNG): one field twice the frame,
        # of which each frame takes a window at a random offset (drawing a new field per frame costs more than the render).
        # Stored as uint8 around 128, so that gain, noise and clipping are one saturating OpenCV call per frame.
        w, h = camera.size
        field = np.clip(np.rint(self._rng.normal(0.0, noise, (2 * h, 2 * w))), -127, 127) + 128 if noise > 0 else np.full((2 * h, 2 * w), 128.0)
        self._noise_field = field.astype(np.uint8)
        # The floor, blurred once: a frame blurs only the window around the marker (what blurring all of it gives there).
        self._floor_blurred = cv2.GaussianBlur(self._floor, (0, 0), blur) if blur > 0 else self._floor
        self._blur_pad = 2 * (int(round(blur * 6 + 1)) | 1)  # twice the kernel size OpenCV takes for this sigma on 8-bit images
        R, t = camera.pose
        self._P = camera.K @ np.column_stack([R, t])  # world -> pixels, once (the camera does not move)

    def render(self, yaw: float, pitch: float = 0.0) -> np.ndarray:
        """One clean-geometry frame (with the current exposure, blur and noise applied)."""
        img = self._floor_blurred.copy()
        uv = marker_corners_world(self.scene, yaw, pitch, self._side) @ self._P[:, :3].T + self._P[:, 3]
        px = (uv[:, :2] / uv[:, 2:3]).astype(np.float32)
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 2
        w, h = self.camera.size
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 > x0 and y1 > y0:
            # The marker into the unblurred floor around it, blurred there: a window `pad` wider than the blur's reach,
            # of which only the part at least `pad / 2` from the window's edges (or at the image's own edges) is kept.
            pad = self._blur_pad if self.blur > 0 else 0
            X0, Y0, X1, Y1 = max(x0 - 2 * pad, 0), max(y0 - 2 * pad, 0), min(x1 + 2 * pad, w), min(y1 + 2 * pad, h)
            window = self._floor[Y0:Y1, X0:X1].copy()
            H = cv2.getPerspectiveTransform(self._tex_corners, px - np.array([X0, Y0], dtype=np.float32))
            cv2.warpPerspective(self._texture, H, (X1 - X0, Y1 - Y0), dst=window, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)
            if self.blur > 0:
                window = cv2.GaussianBlur(window, (0, 0), self.blur)
            k0, l0, k1, l1 = max(x0 - pad, 0), max(y0 - pad, 0), min(x1 + pad, w), min(y1 + pad, h)
            img[l0:l1, k0:k1] = window[l0 - Y0 : l1 - Y0, k0 - X0 : k1 - X0]
        self._gain *= math.exp(self._rng.normal(0.0, self.exposure))
        if self._rng.random() < 0.01:
            self._gain = self._rng.uniform(0.7, 1.3)
        self._gain = min(max(self._gain, 0.5), 1.6)
        r, c = self._rng.integers(0, h), self._rng.integers(0, w)
        # gain x image + noise, rounded and clipped to 0..255 (OpenCV saturates 8-bit results)
        return cv2.addWeighted(img, self._gain, self._noise_field[r : r + h, c : c + w], 1.0, -128.0)

    def read(self) -> Frame | None:
        truth = self.truth()
        if truth is None:
            return None
        t, yaw, pitch = truth
        if self._rng.random() < self.drop:
            return Frame(t, None)
        return Frame(t, self.render(yaw, pitch))


def track_truth(times: np.ndarray, yaw: np.ndarray, pitch: np.ndarray | None = None) -> Truth:
    """A ``truth`` callable walking through a recorded or synthetic track, then None."""
    pitch = np.zeros_like(yaw) if pitch is None else pitch
    it = iter(zip(times, yaw, pitch))
    return lambda: next(((float(t), float(y), float(p)) for t, y, p in it), None)


def intrinsics_dict(camera: Pinhole) -> dict:
    return {"width": camera.size[0], "height": camera.size[1], "matrix": camera.K.tolist(), "distortion": [0.0] * 5}


def checkerboard_images(
    n: int = 15, pattern: tuple[int, int] = (9, 6), square: float = 0.025, camera: Pinhole = Pinhole(), noise: float = 2.0, blur: float = 0.6, seed: int = 0,
) -> list[np.ndarray]:
    """``n`` grey images of a checkerboard (``pattern`` inner corners, ``square`` m) at random poses 0.5-0.9 m away."""
    rng = np.random.default_rng(seed)
    cols, rows = pattern[0] + 1, pattern[1] + 1
    cell = 24
    squares: np.ndarray = np.kron((np.indices((rows, cols)).sum(axis=0) % 2 == 0), np.ones((cell, cell))).astype(np.uint8) * 255
    board: np.ndarray = cv2.copyMakeBorder(255 - squares, cell, cell, cell, cell, cv2.BORDER_CONSTANT, value=255)  # black first square
    bh, bw = board.shape
    S = np.array([[square / cell, 0, -bw * square / cell / 2], [0, square / cell, -bh * square / cell / 2], [0, 0, 1]])
    w, h = camera.size
    images: list[np.ndarray] = []
    while len(images) < n:
        rvec = rng.uniform([-0.6, -0.6, -0.5], [0.6, 0.6, 0.5])
        R, _ = cv2.Rodrigues(rvec)
        z = rng.uniform(0.5, 0.9)
        t = np.array([rng.uniform(-0.15, 0.15) * z, rng.uniform(-0.1, 0.1) * z, z])
        H = camera.K @ np.column_stack([R[:, 0], R[:, 1], t]) @ S
        img: np.ndarray = np.full((h, w), 90, np.uint8)
        img = cv2.warpPerspective(board, H, (w, h), dst=img, borderMode=cv2.BORDER_TRANSPARENT)
        corners = cv2.perspectiveTransform(np.array([[[0, 0], [bw, 0], [bw, bh], [0, bh]]], np.float32), H)[0]
        if (corners < 5).any() or (corners[:, 0] > w - 5).any() or (corners[:, 1] > h - 5).any():
            continue  # board not fully in view: pick another pose
        img = cv2.GaussianBlur(img, (0, 0), blur)
        noisy = img.astype(np.int16) + rng.normal(0.0, noise, img.shape).astype(np.int16)
        images.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return images


def lap_track(laps: float = 2.0, speed: float = 0.5, fps: float = 30.0, radius: float = 0.55, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, yaw, pitch) of a gait-like walk of ``laps`` laps at ``speed`` m/s: 2 Hz wobble in speed and pitch."""
    rng = np.random.default_rng(seed)
    w = speed / radius
    t = np.arange(0.0, laps * 2 * math.pi / w, 1 / fps)
    phase = rng.uniform(0, 2 * math.pi)
    yaw = w * t + 0.02 * np.sin(4 * math.pi * t + phase)
    pitch = 0.02 * np.sin(4 * math.pi * t + phase + 1.0)
    return t, yaw, pitch


def write_video(path: str | Path, t: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, fps: float = 30.0, **camera_kw: Any) -> int:
    """Write the synthetic recording of a track as MJPG; dropped frames are written black. Returns frames written."""
    cam = SyntheticCamera(track_truth(t, yaw, pitch), **camera_kw)
    w, h = cam.camera.size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (w, h), isColor=False)
    if not writer.isOpened():
        raise UserError(f"cannot write video {path}", "give an --out in a directory that exists and you may write to")
    n = 0
    try:
        while (frame := cam.read()) is not None:
            writer.write(frame.image if frame.image is not None else np.zeros((h, w), np.uint8))
            n += 1
    finally:
        writer.release()
    return n
