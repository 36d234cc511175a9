"""``SimRig``: the dry run's whole virtual rig in this process, on simulated time.

One ``TwinRig`` (twin, byte-exact AX-18 bus with its wire-time model, thermal
model) is the ``Stepper`` of one ``SimClock``: the clock is the only clock, and
physics runs at 240 Hz exactly as far as simulated time goes. The host side is
the real one, connected in process:

* the servo bus: ``port``, a ``LoopbackPort`` (dynamixel-sdk's packet code
  and the driver run unchanged; every transaction costs its modeled time:
  bytes at the baud rate, the return delay, ``Faults.usb_latency_ms``);
* the hub encoder: ``encoder``, a ``VirtualEncoder`` writing its lines to an
  in-process cable that ``HubEncoder(opener=rig.encoder.opener)`` reads;
* the camera: ``frames(drop, seed)``, a ``SyntheticCamera`` rendering the
  marker at the twin's pose; ``every_frame(fn)`` runs ``fn`` (a
  ``CameraFeed.step``: the real ArUco tracker) at each of the camera's
  frame times, in the same thread.

No thread, no pty, no OS serial, no wall-clock read: the same seed gives the
same bytes, frames and numbers at any host load. While the rig is open OpenCV
runs in the calling thread (``cv2.setNumThreads(0)``, the previous setting
back at ``close``): a dry run on simulated time is one core's work, and on
frames and windows this small OpenCV's thread pool costs more CPU than it
saves (the tracker's window: 0.33 ms a frame against 0.57 ms, measured). ``at(t, fn)`` runs ``fn`` at
simulated time ``t`` (a fault injected mid-session). ``truth``, ``reset``,
``new_trial``, ``inject`` and ``odometer`` are those of the rig process's
``RigHandle``, so a dry run drives either the same way.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np

from hilgait.clock import SimClock
from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.robot.jointmap import JointMap, default_joint_map
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.loopback import LoopbackPort
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.pty_rig import RigOdometer
from hilgait.sim_twin.reality import Reality
from hilgait.sim_twin.rehearsal import ENCODER_COUNTS_PER_LAP, encoder_kwargs
from hilgait.sim_twin.synthetic_camera import SyntheticCamera
from hilgait.sim_twin.virtual_encoder import VirtualEncoder
from hilgait.sim_twin.virtual_hardware import RigTruth, TwinRig

CAMERA_FPS = 30.0


class Shutter:
    """A camera exposing at ``fps`` on the rig's clock: at each frame time it keeps the twin's pose and runs every listener."""

    def __init__(self, fps: float = CAMERA_FPS) -> None:
        self.period = 1.0 / fps
        self.pose: tuple[float, float, float] | None = None  # (t, yaw, pitch) of the frame being exposed
        self.listeners: list[Callable[[], Any]] = []
        self._next: float | None = None

    def on_tick(self, t: float, yaw: float, pitch: float) -> None:
        if not self.listeners:
            return
        if self._next is None:
            self._next = t
        if t + 1e-9 < self._next:
            return
        self._next = max(self._next + self.period, t)  # never a burst of frames
        self.pose = (t, yaw, pitch) if math.isfinite(yaw) else None
        for fn in self.listeners:
            fn()

    def close(self) -> None:
        self.listeners.clear()


class SimRig:
    """The virtual rig in process on a ``SimClock`` (see the module docstring); a context manager that closes it."""

    def __init__(
        self,
        morphology_name: str = "active",
        faults: Faults = Faults(),
        physics: Reality = TwinPhysics(),
        *,
        joint_map: JointMap | None = None,
        q0: Sequence[float] | None = None,
        counts_per_lap: float = ENCODER_COUNTS_PER_LAP,
        fps: float = CAMERA_FPS,
        lifted: bool = False,
    ) -> None:
        morph = morphology(morphology_name)
        if q0 is None:  # the default gait's start pose: feet on the ground
            q0 = joint_trajectory(default_genome(morph), morph, np.zeros(1)).q[0]
        jmap = joint_map or default_joint_map(morph)
        jmap.check_for(morph)
        faults.check_servos(len(jmap.joints))
        self.morphology = morph
        self.faults = faults
        self.clock = SimClock(0.0, stepper=self)
        self.encoder = VirtualEncoder(**encoder_kwargs(counts_per_lap, faults.encoder_dropouts, faults.seed), pty=False)
        self.shutter = Shutter(fps)
        self.core = TwinRig(morph.name, jmap, faults, True, [self.encoder, self.shutter], q0, self.clock.now(), physics, lifted)  # lifted: the bench
        self.port = LoopbackPort(self.core, self.clock, name="virtual-bus (in process)")
        self.attachments = ({"kind": "hub_encoder", "port": self.encoder.port, "counts_per_lap": counts_per_lap},)
        self._timers: list[tuple[float, int, Callable[[], Any]]] = []
        self._order = 0
        self._cv_threads: int | None = cv2.getNumThreads()
        cv2.setNumThreads(0)

    # -- Stepper (the clock calls these) ------------------------------------------------
    def next_step_at(self) -> float:
        physics = self.core.next_step_at()
        return min(physics, self._timers[0][0]) if self._timers else physics

    def step(self, now: float) -> None:
        if self.core.next_step_at() <= now:
            self.core.step(now)
        while self._timers and self._timers[0][0] <= now:
            heapq.heappop(self._timers)[2]()

    # -- the host side ---------------------------------------------------------------
    def frames(self, drop: float = 0.0, seed: int = 0) -> SyntheticCamera:
        """The camera's frames: each ``read`` renders the pose of the current frame time."""
        return SyntheticCamera(lambda: self.shutter.pose, drop=drop, seed=seed)

    def every_frame(self, fn: Callable[[], Any]) -> None:
        """Run ``fn`` at each frame time (the host's camera loop, in lockstep)."""
        self.shutter.listeners.append(fn)

    def at(self, t: float, fn: Callable[[], Any]) -> None:
        """Run ``fn`` once simulated time reaches ``t``."""
        heapq.heappush(self._timers, (float(t), self._order, fn))
        self._order += 1

    # -- what RigHandle offers ---------------------------------------------------------------
    def truth(self) -> RigTruth:
        return self.core.truth()

    def reset(self, q0: Sequence[float] | None = None) -> None:
        self.core.reset(None if q0 is None else [float(x) for x in q0], self.clock.now())

    def new_trial(self) -> None:
        self.core.twin.new_trial()

    def inject(self, **faults: Any) -> None:
        """``RigHandle.inject``'s faults, and ``encoder_dropout=seconds`` (the hub encoder says nothing for that long, from now)."""
        if "encoder_dropout" in faults:
            self.encoder.silence(self.clock.now(), faults.pop("encoder_dropout"))
        self.core.inject(faults, self.clock.now())

    def odometer(self) -> RigOdometer:
        return RigOdometer(self)

    def close(self) -> None:
        if self._cv_threads is not None:
            cv2.setNumThreads(self._cv_threads)
            self._cv_threads = None
        self.core.close()

    def __enter__(self) -> SimRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
