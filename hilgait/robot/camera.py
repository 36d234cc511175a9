"""Camera tracker: an ArUco marker on the robot's body, seen by a calibrated camera, gives the hub angle.

Per frame: ``cv2.aruco.ArucoDetector`` finds the marker (first in a window
around its last position, then in the whole frame); its centre is the
intersection of the marker's diagonals (exact under perspective), undistorted
to a ray d = (x, y, 1); the ray meets the plane of the marker's circle
(centre c, unit normal n, from ``hilgait calibrate hub``) at

    P = d (n . c) / (n . d),    angle = atan2((P - c) . (n x e0), (P - c) . e0)

with e0 the circle's zero direction. A camera near the hub axis sees the body's
ride height (beam pitch) only as a radial shift, not as angle. Confidence is
exp(-0.5 ((rho - r) / 0.05 r)^2) for the point's radius rho against the
circle's r; sigma = sigma_px z / f / r / confidence (rad). A frame without
the marker, or below ``min_confidence``, is reported lost with its reason:
nothing is guessed.
"""

from __future__ import annotations

import math
import queue
import threading
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from hilgait.clock import Clock, WallClock
from hilgait.errors import UserError
from hilgait.robot.aruco import aruco_detector, detect_marker, marker_centre
from hilgait.robot.camera_model import CameraCal, MarkerCal
from hilgait.robot.encoder import StaleOdometry
from hilgait.robot.fusion import CAMERA, Measurement
from hilgait.robot.interface import HubReading


@dataclass(frozen=True)
class Frame:
    t: float  # s, exposure time on the host clock
    image: np.ndarray | None  # grey or BGR; None = the frame was lost in transport


class FrameSource(Protocol):
    """Frames in time order; ``read`` blocks for the next one and returns None at the end of the stream."""

    def read(self) -> Frame | None: ...


class VideoSource:
    """``cv2.VideoCapture`` on a device index or a video file.

    File timestamps come from the file (CAP_PROP_POS_MSEC) plus ``t0``; device
    frames are stamped ``clock.now() - latency`` when they arrive.
    """

    def __init__(self, source: int | str, t0: float = 0.0, latency: float = 0.0, clock: Clock | None = None) -> None:
        self.is_file = not isinstance(source, int)
        self._cap = cv2.VideoCapture(source if self.is_file else int(source))
        if not self._cap.isOpened():
            kind = "video file" if self.is_file else "camera"
            raise UserError(f"cannot open {kind} {source!r}", "check the path or device index")  # --video, --camera or [rig].camera
        self._t0, self._latency, self._clock = t0, latency, clock or WallClock()
        self.fps = self._cap.get(cv2.CAP_PROP_FPS) or 30.0

    def read(self) -> Frame | None:
        ok, image = self._cap.read()
        if self.is_file:
            if not ok:
                return None
            return Frame(self._t0 + self._cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0, image)
        return Frame(self._clock.now() - self._latency, image if ok else None)

    def close(self) -> None:
        self._cap.release()


@dataclass(frozen=True)
class Track:
    """The tracker's verdict on one frame."""

    t: float
    angle: float  # rad in [-pi, pi); NaN when lost
    sigma: float  # rad; inf when lost
    confidence: float  # 0..1
    lost: bool
    reason: str  # "" when tracked, else why not: "no frame", "no marker", "off circle"
    centre_px: tuple[float, float] | None = None


def ray_to_circle(xy: np.ndarray, centre: np.ndarray, normal: np.ndarray, zero: np.ndarray) -> tuple[float, float, float]:
    """(angle, rho, depth) of the undistorted normalized image point ``xy`` on the circle's plane.

    Scalar arithmetic on the three-vectors (it runs for every frame; numpy's cross product alone cost more than the rest)."""
    x, y = float(xy[0]), float(xy[1])
    (n0, n1, n2), (c0, c1, c2), (e0, e1, e2) = normal.tolist(), centre.tolist(), zero.tolist()
    s = (n0 * c0 + n1 * c1 + n2 * c2) / (n0 * x + n1 * y + n2)  # d = (x, y, 1) meets the plane at s d
    v0, v1, v2 = s * x - c0, s * y - c1, s - c2
    u0, u1, u2 = n1 * e2 - n2 * e1, n2 * e0 - n0 * e2, n0 * e1 - n1 * e0  # n x e0: the circle's 90-degree direction
    return math.atan2(v0 * u0 + v1 * u1 + v2 * u2, v0 * e0 + v1 * e1 + v2 * e2), math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), s


class MarkerTracker:
    """Frame -> ``Track`` for one calibrated camera and marker circle."""

    def __init__(self, camera: CameraCal, marker: MarkerCal, sigma_px: float = 0.3, min_confidence: float = 0.2, roi_scale: float = 3.0) -> None:
        if marker.centre is None:
            # the calibration file has no [marker].centre
            raise UserError(
                "the marker circle is not calibrated",
                "run `hilgait calibrate hub --video FILE` first",
            )
        self.camera, self.marker = camera, marker
        self.K, self.dist = camera.K, camera.dist
        self.centre, self.normal, self.zero = (np.array(v, dtype=float) for v in (marker.centre, marker.normal, marker.zero))
        self.radius = float(marker.radius or 0.0)
        self.sigma_px, self.min_confidence, self.roi_scale = sigma_px, min_confidence, roi_scale
        self._detector = aruco_detector(marker.dictionary)
        # In the window around the last corners (side ~ roi_scale x the marker's extent), a candidate with a perimeter below
        # 1 / roi_scale of the window's side (about a quarter of the last marker's perimeter) is floor texture, not the marker.
        self._roi_detector = aruco_detector(marker.dictionary, min_perimeter_rate=1.0 / roi_scale)
        self._last: np.ndarray | None = None  # corners in the last frame that showed the marker

    def _find(self, grey: np.ndarray) -> np.ndarray | None:
        if self._last is not None:
            lo, hi = self._last.min(axis=0), self._last.max(axis=0)
            half = (hi - lo).max() * self.roi_scale / 2 + 8
            mid = (lo + hi) / 2
            x0, y0 = (int(max(v, 0)) for v in mid - half)
            x1, y1 = int(min(mid[0] + half, grey.shape[1])), int(min(mid[1] + half, grey.shape[0]))
            if x1 - x0 > 16 and y1 - y0 > 16:
                c = detect_marker(self._roi_detector, grey[y0:y1, x0:x1], self.marker.id)
                if c is not None:
                    return c + (x0, y0)
        return detect_marker(self._detector, grey, self.marker.id)

    def track(self, frame: Frame) -> Track:
        if frame.image is None:  # lost in transport: the marker was not seen gone, so the next frame still looks near its last corners
            return Track(frame.t, math.nan, math.inf, 0.0, True, "no frame")
        grey = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
        corners = self._find(grey)
        self._last = corners
        if corners is None:
            return Track(frame.t, math.nan, math.inf, 0.0, True, "no marker")
        px = marker_centre(corners)
        xy = cv2.undistortPoints(px.reshape(1, 1, 2), self.K, self.dist).reshape(2)
        angle, rho, depth = ray_to_circle(xy, self.centre, self.normal, self.zero)
        confidence = math.exp(-0.5 * ((rho - self.radius) / (0.05 * self.radius)) ** 2)
        if confidence < self.min_confidence:
            return Track(frame.t, math.nan, math.inf, confidence, True, "off circle", (float(px[0]), float(px[1])))
        sigma = self.sigma_px * depth / self.K[0, 0] / self.radius / confidence
        return Track(frame.t, angle, sigma, confidence, False, "", (float(px[0]), float(px[1])))


class CameraFeed:
    """Tracker + frame source as a measurement stream for the filter, and a camera-only ``Odometer``.

    ``step()`` tracks one frame in the caller's thread (lockstep runs);
    ``start()`` runs the loop in a background thread for a live camera (OpenCV
    releases the GIL while it detects). ``poll()`` drains new measurements.
    """

    def __init__(self, tracker: MarkerTracker, source: FrameSource, path_radius: float = 0.55, stale_s: float = 0.5, clock: Clock | None = None) -> None:
        self.tracker, self.source, self.path_radius, self.stale_s = tracker, source, path_radius, stale_s
        self.clock = clock or WallClock()
        self._queue: queue.SimpleQueue[Measurement] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.frames = self.lost = 0
        self.lost_reasons: dict[str, int] = {}
        self.ended = False
        self._unwrapped: tuple[float, float, float] | None = None  # (t, angle, raw) for read()

    def step(self) -> Track | None:
        frame = self.source.read()
        if frame is None:
            self.ended = True
            return None
        tr = self.tracker.track(frame)
        self.frames += 1
        if tr.lost:
            self.lost += 1
            self.lost_reasons[tr.reason] = self.lost_reasons.get(tr.reason, 0) + 1
        else:
            self._queue.put(Measurement(tr.t, tr.angle, tr.sigma, CAMERA))
        return tr

    def start(self) -> None:
        def loop() -> None:
            while not self._stop.is_set() and self.step() is not None:
                pass

        self._thread = threading.Thread(target=loop, name="hilgait-camera", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def poll(self) -> list[Measurement]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def read(self) -> HubReading:
        """Camera only: the newest tracked angle, unwrapped frame to frame (|step| < pi)."""
        for m in self.poll():
            if self._unwrapped is None:
                self._unwrapped = (m.t, m.angle, m.angle)
            else:
                _, a, raw = self._unwrapped
                step = (m.angle - raw + math.pi) % (2 * math.pi) - math.pi
                self._unwrapped = (m.t, a + step, m.angle)
            self._sigma = m.sigma
        if self._unwrapped is None or self.clock.now() - self._unwrapped[0] > self.stale_s:
            raise StaleOdometry(f"camera has not seen the marker for {self.stale_s} s ({self.lost} of {self.frames} frames lost)")
        t, a, _ = self._unwrapped
        return HubReading(t=t, angle=a, arc=self.path_radius * a, sigma=self.path_radius * self._sigma)
