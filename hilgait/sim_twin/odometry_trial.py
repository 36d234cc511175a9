"""A twin trial measured by the real odometry path: virtual encoder on a pty + synthetic camera + tracker + KF.

The twin is stepped in lockstep at 240 Hz by a ``Clock`` whose ``sleep_until``
also ticks the virtual encoder (``on_tick``) and shoots a camera frame every
1/fps s, tracked at once. The trial loop (``run_trial``) reads the odometer
under test; the twin's ground truth is read at the same ticks, so the
distance error is the odometer's alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilgait.calibration.file import CameraCal, MarkerCal
from hilgait.calibration.hub import fit_circle, marker_observations
from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.robot.camera import CameraFeed, MarkerTracker
from hilgait.robot.encoder import HubEncoder
from hilgait.robot.fusion import FusedOdometer, HubFilter
from hilgait.robot.interface import HubReading, Odometer
from hilgait.sim_twin.synthetic_camera import Pinhole, SyntheticCamera, lap_track, track_truth
from hilgait.sim_twin.twin import PHYSICS_HZ, TwinRobot
from hilgait.sim_twin.virtual_encoder import VirtualEncoder
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig


def synthetic_calibration(camera: Pinhole = Pinhole(), seed: int = 11) -> tuple[CameraCal, MarkerCal]:
    """Known intrinsics and a marker circle fitted, as a user would, from a synthetic 1.1-lap video."""
    cam = CameraCal(camera.size[0], camera.size[1], tuple(tuple(r) for r in camera.K.tolist()), (0.0,) * 5, 0.0)
    t, yaw, pitch = lap_track(1.1, seed=seed)
    frames = [f.image for f in iter(SyntheticCamera(track_truth(t, yaw, pitch), camera=camera, drop=0.0, seed=seed).read, None) if f.image is not None]
    return cam, fit_circle(*marker_observations(frames, cam, MarkerCal()))


class RigClock:
    """Sim time; ``sleep_until`` steps physics and feeds the virtual sensors."""

    def __init__(self, twin: TwinRobot, encoder: VirtualEncoder | None, feed: CameraFeed | None, fps: float) -> None:
        self.twin, self.encoder, self.feed, self.fps = twin, encoder, feed, fps
        self._next_frame = 0.0

    def now(self) -> float:
        return self.twin.sim_time

    def sleep_until(self, t: float) -> None:
        while self.twin.sim_time < t - 1e-9:
            self.twin.step_until(self.twin.sim_time + 1.0 / PHYSICS_HZ)
            yaw, pitch = self.twin.hub_angles()
            if self.encoder is not None:
                self.encoder.on_tick(self.twin.sim_time, yaw, pitch)
            if self.feed is not None and self.twin.sim_time >= self._next_frame - 1e-9:
                self.feed.step()
                self._next_frame += 1.0 / self.fps


class _Rig:
    """The twin as a ``Robot`` whose clock is the ``RigClock``."""

    def __init__(self, twin: TwinRobot, clock: RigClock) -> None:
        self.twin, self.clock, self.morphology = twin, clock, twin.morphology

    def read(self):
        return self.twin.read()

    def write(self, targets: np.ndarray) -> None:
        self.twin.write(targets)


class _Split:
    """One measurement stream read by several filters, each through its own ``_View``."""

    def __init__(self, src, n: int, sigma_angle: float = 0.0) -> None:
        self.src, self.sigma_angle = src, sigma_angle
        self.bufs: list[list[Any]] = [[] for _ in range(n)]


class _View:
    def __init__(self, split: _Split, i: int) -> None:
        self.split, self.i, self.sigma_angle = split, i, split.sigma_angle

    def poll(self) -> list:
        got = list(self.split.src.poll())
        for b in self.split.bufs:
            b += got
        out, self.split.bufs[self.i] = self.split.bufs[self.i], []
        return out


class _Tee:
    """Reads every odometer under test and the ground truth at the same tick."""

    def __init__(self, main: Odometer, others: dict[str, Odometer], truth: Odometer) -> None:
        self.main, self.others, self.truth = main, others, truth
        self.records: dict[str, list[float]] = {"truth": [], **{k: [] for k in others}}

    def read(self) -> HubReading:
        self.records["truth"].append(self.truth.read().arc)
        for k, o in self.others.items():
            self.records[k].append(o.read().arc)
        return self.main.read()


@dataclass
class OdometryResult:
    truth: float  # m, ground-truth distance over the scored periods
    distance: dict[str, float] = field(default_factory=dict)  # m, per odometer
    lost_frames: int = 0
    frames: int = 0
    garbage_lines: int = 0
    rejected: dict[str, int] = field(default_factory=dict)

    def error(self, name: str) -> float:
        """Relative distance error of one odometer."""
        return (self.distance[name] - self.truth) / self.truth


def odometry_trial(
    morphology_name: str = "active",
    config: TrialConfig = TrialConfig(),
    fps: float = 30.0,
    drop: float = 0.05,
    counts_per_lap: float = 2400.0,
    encoder_faults: dict | None = None,
    seed: int = 0,
    calibration: tuple[CameraCal, MarkerCal] | None = None,
) -> OdometryResult:
    """One default-genome trial scored by the fused odometer, with encoder-only and camera-only filters alongside."""
    morph = morphology(morphology_name)
    cam_cal, marker = calibration or synthetic_calibration()
    twin = TwinRobot(morph)
    genome = default_genome(morph)
    twin.reset(joint_trajectory(genome, morph, np.zeros(1), config.timing).q[0])
    venc = VirtualEncoder(counts_per_lap, rate_hz=250.0, seed=seed, **(encoder_faults or {}))
    truth = lambda: (twin.sim_time, *twin.hub_angles())  # noqa: E731
    feed = CameraFeed(MarkerTracker(cam_cal, marker), SyntheticCamera(truth, drop=drop, seed=seed), path_radius=morph.hub_radius)
    clock = RigClock(twin, venc, feed, fps)
    enc = HubEncoder(venc.port, counts_per_lap, morph.hub_radius, clock=clock, stale_s=0.5)
    try:
        hf = lambda: HubFilter(path_radius=morph.hub_radius)  # noqa: E731
        e_split, c_split = _Split(enc, 2, enc.sigma_angle), _Split(feed, 2)
        fused = FusedOdometer(_View(e_split, 0), _View(c_split, 0), hf(), clock=clock)
        enc_only = FusedOdometer(encoder=_View(e_split, 1), hub_filter=hf(), clock=clock)
        cam_only = FusedOdometer(camera=_View(c_split, 1), hub_filter=hf(), clock=clock)
        enc.open()  # before the warm-up: opening a port flushes what it had buffered
        clock.sleep_until(0.2)  # sensors warm up before the trial starts
        tee = _Tee(fused, {"encoder": enc_only, "camera": cam_only}, twin.odometer)
        with twin:
            res = run_trial(_Rig(twin, clock), tee, genome, config)  # type: ignore[arg-type]  # torque is the twin's (the with above)
        n = config.ticks_per_period
        s, e = config.warmup_periods * n, (config.warmup_periods + config.periods) * n
        dist = {k: v[e] - v[s] for k, v in tee.records.items()}
        out = OdometryResult(truth=dist.pop("truth"), distance={"fused": res.distance, **dist})
        out.frames, out.lost_frames, out.garbage_lines = feed.frames, feed.lost, enc.stats.garbage
        out.rejected = dict(fused.filter.stats.rejected)
        return out
    finally:
        enc.close()
        venc.close()
        twin.close()
