"""Kalman fusion of the hub encoder and the camera: one fused ``Odometer``.

State x = [theta, omega, b]: the unwrapped hub angle (rad) in the frame of the
first sensor heard, its rate (rad/s), and the camera's angular offset from
that frame (rad). Constant-velocity model with white angular acceleration of
spectral density q (rad^2/s^3) and a slow random walk of b::

    F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]]
    Q = q [[dt^3/3, dt^2/2, 0], [dt^2/2, dt, 0], [0, 0, 0]] + diag(0, 0, q_b dt)

Encoder: z = theta + e_k, H = [1, 0, 0]; e_k is the anchor of encoder epoch k
(fixed when the epoch's first sample arrives, so a board reset does not jump
the estimate). Camera: z = wrap(theta + b), H = [1, 0, 1], its innovation
wrapped into [-pi, pi). Each measurement is applied at its own timestamp with
its own R = sigma^2; innovations with Mahalanobis distance y^2 / S > ``gate``
(default 10.83, chi-square 1 dof at 99.9 %) are rejected, and ``reanchor_after``
rejections in a row re-anchor that sensor (it moved, the filter did not).
Outputs: arc = r theta, speed = r omega and their 1-sigma, r the path radius.

Measurements arrive late (a camera frame is processed after newer encoder
lines). The filter keeps a committed state at ``now - lag`` and replays the
newer measurements, sorted, on a copy at every read, so ordering is exact
for any latency up to ``lag``; older stragglers are dropped and counted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hilgait.clock import Clock, WallClock
from hilgait.robot.encoder import EncoderSample, StaleOdometry
from hilgait.robot.interface import HubReading

GATE_D2 = 10.83  # chi-square, 1 dof, 99.9 %
ENCODER, CAMERA = "encoder", "camera"
_H = {ENCODER: np.array([[1.0, 0.0, 0.0]]), CAMERA: np.array([[1.0, 0.0, 1.0]])}


@dataclass(frozen=True)
class Measurement:
    """One hub-angle measurement for the filter."""

    t: float  # s
    angle: float  # rad; the camera's is wrapped to [-pi, pi), the encoder's unwrapped
    sigma: float  # rad, 1-sigma
    sensor: str  # ENCODER or CAMERA
    epoch: int = 0  # encoder epoch (see hilgait.robot.encoder)


@dataclass(frozen=True)
class HubEstimate:
    t: float
    angle: float  # rad
    rate: float  # rad/s
    arc: float  # m
    speed: float  # m/s
    sigma_arc: float  # m
    sigma_speed: float  # m/s


@dataclass
class FilterStats:
    accepted: dict[str, int] = field(default_factory=lambda: {ENCODER: 0, CAMERA: 0})
    rejected: dict[str, int] = field(default_factory=lambda: {ENCODER: 0, CAMERA: 0})
    reanchored: dict[str, int] = field(default_factory=lambda: {ENCODER: 0, CAMERA: 0})
    late: int = 0

    def add(self, other: FilterStats) -> None:
        for mine, theirs in ((self.accepted, other.accepted), (self.rejected, other.rejected), (self.reanchored, other.reanchored)):
            for k, v in theirs.items():
                mine[k] = mine.get(k, 0) + v
        self.late += other.late


def wrap(a: float) -> float:
    """Angle into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def transition(dt: float, q: float, q_b: float) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of the constant-velocity model over ``dt`` (see the module docstring)."""
    F = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    c = q * (dt**2 / 2)
    Q = np.array([[q * (dt**3 / 3), c, 0.0], [c, q * dt, 0.0], [0.0, 0.0, q_b * dt]])
    return F, Q


def _reciprocal(S: np.ndarray) -> np.ndarray:
    """The inverse of a 1x1 innovation covariance: the same number ``numpy.linalg.inv`` gives, without LAPACK's call."""
    return 1.0 / S


class HubFilter:
    """The filter alone: feed ``Measurement``s in time order, ask for the estimate at any later time."""

    def __init__(
        self, path_radius: float = 0.55, accel_psd: float = 2.0, offset_psd: float = 1e-8, rate_sigma0: float = 2.0,
        gate: float = GATE_D2, reanchor_after: int = 15,
    ) -> None:
        if not path_radius > 0 or not accel_psd > 0 or offset_psd < 0 or not gate > 0:
            raise ValueError("need path_radius > 0, accel_psd > 0, offset_psd >= 0, gate > 0")
        self.path_radius = path_radius
        self.q, self.q_b, self.gate = accel_psd, offset_psd, gate
        self._rate_sigma0, self._reanchor_after = rate_sigma0, reanchor_after
        # filterpy imported here, not at the top: it loads all of scipy.stats (~1.5 s of CPU), which every hilgait start
        # would pay (a twin session, `--help`, each test subprocess) though only a fused odometer uses it.
        from filterpy.kalman import KalmanFilter

        self.kf = KalmanFilter(dim_x=3, dim_z=1)
        self.kf.inv = _reciprocal  # filterpy's hook for the inverse of S (dim_z = 1); a measurement costs it ~20 % less
        self.t: float | None = None  # time of the state
        self.anchors: dict[int, float] = {}  # encoder epoch -> e_k
        self.misses = {ENCODER: 0, CAMERA: 0}
        self.stats = FilterStats()
        self._transitions: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # dt -> (F, Q), read-only: a few dozen dt's recur

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``transition(dt)`` for this filter's q and q_b, kept for the dt's that recur (the encoder's grid, the camera's)."""
        FQ = self._transitions.get(dt)
        if FQ is None:
            if len(self._transitions) >= 256:
                self._transitions.clear()
            F, Q = FQ = transition(dt, self.q, self.q_b)
            F.flags.writeable = Q.flags.writeable = False  # shared between measurements: nothing may change them
            self._transitions[dt] = FQ
        return FQ

    # -- state snapshots (for the fixed-lag replay) ---------------------------
    # The state's arrays are never changed in place (filterpy's predict and update make new ones, the re-anchoring
    # below changes copies), so a snapshot holds them, not copies of them: one is taken after every measurement.
    def snapshot(self) -> tuple:
        return (self.kf.x, self.kf.P, self.t, dict(self.anchors), dict(self.misses))

    def restore(self, snap: tuple) -> None:
        self.kf.x, self.kf.P, self.t, anchors, misses = snap
        self.anchors, self.misses = dict(anchors), dict(misses)

    # -- filtering ----------------------------------------------------------------
    def _start(self, m: Measurement) -> None:
        # Camera first: the camera defines the frame (b = 0, known). Encoder first: b unknown until a frame arrives.
        self.kf.x = np.array([[m.angle], [0.0], [0.0]])
        self.kf.P = np.diag([m.sigma**2, self._rate_sigma0**2, 0.0 if m.sensor == CAMERA else math.pi**2])
        self.t = m.t
        if m.sensor == ENCODER:
            self.anchors[m.epoch] = 0.0

    def _anchor_encoder(self, m: Measurement) -> None:
        # Encoder epoch k starts where the filter is now; the filter's error there becomes camera offset.
        self.anchors[m.epoch] = float(self.kf.x[0, 0]) - m.angle
        P = self.kf.P.copy()
        P[2, 2] += P[0, 0]
        self.kf.P = P

    def _anchor_camera(self, m: Measurement) -> None:
        x, P = self.kf.x.copy(), self.kf.P.copy()
        x[2, 0] = wrap(m.angle - float(x[0, 0]))
        P[2, :] = P[:, 2] = 0.0
        P[2, 2] = P[0, 0] + m.sigma**2
        self.kf.x, self.kf.P = x, P

    def update(self, m: Measurement, record: bool = True) -> bool:
        """Apply one measurement at ``m.t`` (not before the state's time); True if accepted.

        ``record=False`` leaves ``stats`` alone (a tentative replay)."""
        if not (math.isfinite(m.angle) and m.sigma > 0 and m.sensor in _H):
            raise ValueError(f"bad measurement {m!r}: need a finite angle, sigma > 0 and sensor in {tuple(_H)}")
        if self.t is None:
            self._start(m)
            self.stats.accepted[m.sensor] += record
            return True
        if m.t < self.t:
            self.stats.late += record
            return False
        F, Q = self._transition(m.t - self.t)
        self.kf.predict(F=F, Q=Q)
        self.t = m.t
        H = _H[m.sensor]
        if m.sensor == ENCODER and m.epoch not in self.anchors:
            self._anchor_encoder(m)
        x, P = self.kf.x, self.kf.P
        # H x and H P H' written out for the two H's (the same sums numpy's products make: H's entries are 0 and 1)
        if m.sensor == ENCODER:
            predicted = float(x[0, 0])
            z = m.angle + self.anchors[m.epoch]
            S = float(P[0, 0]) + m.sigma**2
        else:
            predicted = float(x[0, 0] + x[2, 0])
            z = predicted + wrap(m.angle - predicted)
            S = float((P[0, 0] + P[2, 0]) + (P[0, 2] + P[2, 2])) + m.sigma**2
        d2 = (z - predicted) ** 2 / S
        if d2 > self.gate:
            self.stats.rejected[m.sensor] += record
            self.misses[m.sensor] += 1
            if self.misses[m.sensor] >= self._reanchor_after:
                (self._anchor_encoder if m.sensor == ENCODER else self._anchor_camera)(m)
                self.stats.reanchored[m.sensor] += record
                self.misses[m.sensor] = 0
            return False
        self.misses[m.sensor] = 0
        self.kf.update(np.array([[z]]), R=np.array([[m.sigma**2]]), H=H)
        self.stats.accepted[m.sensor] += record
        return True

    def estimate(self, t: float | None = None) -> HubEstimate:
        """The state predicted to ``t`` (default: the state's own time), without changing it."""
        if self.t is None:
            raise StaleOdometry("no hub measurement yet: is the encoder or camera connected?")
        t = self.t if t is None else max(t, self.t)
        F, Q = self._transition(t - self.t)
        x = F @ self.kf.x
        P = F @ self.kf.P @ F.T + Q
        r = self.path_radius
        return HubEstimate(
            t=t, angle=float(x[0, 0]), rate=float(x[1, 0]), arc=r * float(x[0, 0]), speed=r * float(x[1, 0]),
            sigma_arc=r * math.sqrt(max(P[0, 0], 0.0)), sigma_speed=r * math.sqrt(max(P[1, 1], 0.0)),
        )


class EncoderStream(Protocol):
    sigma_angle: float

    def poll(self) -> Sequence[EncoderSample]: ...


class CameraStream(Protocol):
    def poll(self) -> Sequence[Measurement]: ...


class FusedOdometer:
    """The fused ``Odometer``: polls the encoder and/or camera, filters, reads at ``clock.now()``.

    ``read`` raises ``StaleOdometry`` when no measurement was accepted within
    ``stale_s``: a trial must not be scored from a prediction alone.
    """

    def __init__(
        self, encoder: EncoderStream | None = None, camera: CameraStream | None = None, hub_filter: HubFilter | None = None,
        clock: Clock | None = None, lag: float = 0.1, stale_s: float = 0.5,
    ) -> None:
        if encoder is None and camera is None:
            raise ValueError("a fused odometer needs an encoder, a camera, or both")
        self.encoder, self.camera = encoder, camera
        self.filter = hub_filter or HubFilter()
        self.clock = clock or WallClock()
        self.lag, self.stale_s = lag, stale_s
        self._pending: list[Measurement] = []
        self._last_accepted = -math.inf
        # The replay kept from the last read, one entry per pending measurement from the first: the filter's state
        # after it, whether it was accepted, and what it added to the stats (committing it adopts these, not redoes it).
        self._replay: list[tuple[tuple, bool, FilterStats]] = []

    def _gather(self) -> None:
        new: list[Measurement] = []
        if self.encoder is not None:
            sigma = self.encoder.sigma_angle
            new += [Measurement(s.t, s.angle, sigma, ENCODER, s.epoch) for s in self.encoder.poll()]
        if self.camera is not None:
            new += list(self.camera.poll())
        if not new:
            return
        new.sort(key=lambda m: m.t)
        if self._pending and new[0].t < self._pending[-1].t:
            self._replay = []  # it goes before measurements already replayed: replay from the committed state
        self._pending += new
        self._pending.sort(key=lambda m: m.t)

    def estimate(self) -> HubEstimate:
        """Commit measurements older than ``now - lag``, replay the rest on a copy, predict to now.

        The replay is kept between reads: a later read replays only the measurements that arrived since,
        and committing a replayed measurement adopts the state its replay reached (unless one arrived out
        of order: then from the committed state). The same updates in the same order: the same numbers.
        """
        self._gather()
        now = self.clock.now()
        f = self.filter
        k = 0
        while k < len(self._pending) and self._pending[k].t <= now - self.lag:
            if k < len(self._replay):
                state, accepted, delta = self._replay[k]
                f.restore(state)
                f.stats.add(delta)
            else:
                accepted = f.update(self._pending[k])
            if accepted:
                self._last_accepted = max(self._last_accepted, self._pending[k].t)
            k += 1
        self._pending, self._replay = self._pending[k:], self._replay[k:]
        est: HubEstimate | None
        if self._pending:
            committed = f.snapshot()
            if self._replay:
                f.restore(self._replay[-1][0])
            stats = f.stats
            try:
                for m in self._pending[len(self._replay):]:
                    f.stats = FilterStats()
                    accepted = f.update(m)
                    if accepted:
                        self._last_accepted = max(self._last_accepted, m.t)
                    self._replay.append((f.snapshot(), accepted, f.stats))
            finally:
                f.stats = stats
            est = f.estimate(now)
            f.restore(committed)
        else:
            est = f.estimate(now) if f.t is not None else None
        if est is None or now - self._last_accepted > self.stale_s:
            raise StaleOdometry(f"no hub measurement accepted in the last {self.stale_s} s: check the encoder and the camera")
        return est

    def read(self) -> HubReading:
        e = self.estimate()
        return HubReading(t=e.t, angle=e.angle, arc=e.arc, sigma=e.sigma_arc)
