"""``TwinRobot``: the rig in PyBullet, behind the same ``Robot`` interface as the hardware.

Servos are modelled as AX-18As: position control limited to the AX-18's
stall torque (1.8 N m), a DC motor's torque-speed line (no-load speed
10.2 rad/s), goals and readings quantized to the AX's 0.29-degree tick. Physics runs at 240 Hz; the twin's
``clock`` advances physics when the runner sleeps, so a trial runs as fast as
the CPU allows. Each ``TwinRobot`` owns its own ``BulletClient`` (DIRECT by
default), so twins in one process never share state; ``reset`` rebuilds the
world from scratch, which makes every episode bit-for-bit repeatable.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from types import TracebackType

import numpy as np

from hilgait.morphology import (
    AX18_MAX_SPEED_RAD_S,
    AX18_STALL_TORQUE_NM,
    AX18_TICK_RAD,
    Morphology,
)
from hilgait.robot.interface import HubReading, JointState
from hilgait.sim_twin.rig import HUB_JOINTS, rig_urdf

@contextlib.contextmanager
def _quiet_stdio() -> Iterator[None]:
    """Silence the C-level banners PyBullet prints on import and connect (fds 1 and 2)."""
    sys.stdout.flush()
    sys.stderr.flush()
    libc = ctypes.CDLL(None)
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        libc.fflush(None)  # C stdio may buffer the banner: drop it before restoring the fds
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


with _quiet_stdio():  # PyBullet prints its build time on import
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

PHYSICS_HZ = 240.0
FOOT_FRICTION = 0.9
HUB_FRICTION_NM = 0.02  # bearing friction at the hub yaw axis
POSITION_GAIN = 0.3  # PyBullet's dimensionless position gain for the servo model
VELOCITY_GAIN = 1.0
# A DC motor's torque falls linearly with speed, tau = tau_stall (1 - w / w0): the same as a
# stall-torque-limited motor plus viscous damping b = tau_stall / w0 (0.18 N m s/rad). PyBullet's
# joint damping gives that curve for free, so unloaded servos top out at the AX-18's 10.2 rad/s.
SERVO_DAMPING = AX18_STALL_TORQUE_NM / AX18_MAX_SPEED_RAD_S


def tick_limits(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first and last whole tick inside each joint's limits."""
    return np.ceil(np.asarray(lower) / AX18_TICK_RAD - 1e-9), np.floor(np.asarray(upper) / AX18_TICK_RAD + 1e-9)


def quantize_within(q: np.ndarray, lo_ticks: np.ndarray, hi_ticks: np.ndarray) -> np.ndarray:
    """Round to the nearest tick, clamped to the ticks inside the limits (any input, even huge)."""
    # minimum/maximum rather than np.clip: same result, a third of the call overhead on the hot path
    return np.minimum(np.maximum(np.rint(np.asarray(q, dtype=float) / AX18_TICK_RAD), lo_ticks), hi_ticks) * AX18_TICK_RAD


def connect(gui: bool = False) -> BulletClient:
    """A private PyBullet client: DIRECT (headless) unless a window is asked for."""
    with _quiet_stdio():
        return BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)


class TwinClock:
    """Simulated time: ``sleep_until`` steps the twin's physics instead of waiting."""

    def __init__(self, twin: TwinRobot) -> None:
        self._twin = twin

    def now(self) -> float:
        return self._twin.sim_time

    def sleep_until(self, t: float) -> None:
        self._twin.step_until(t)


class TwinOdometer:
    """Ground truth: the hub yaw angle (unwrapped by the continuous joint) and the beam pitch."""

    def __init__(self, twin: TwinRobot) -> None:
        self._twin = twin

    def read(self) -> HubReading:
        angle, pitch = self._twin.hub_angles()
        return HubReading(t=self._twin.sim_time, angle=angle, arc=angle * self._twin.morphology.hub_radius, sigma=0.0, pitch=pitch)


class TwinRobot:
    """The PyBullet rig as a ``Robot``; torque is on only inside ``with``."""

    def __init__(self, morph: Morphology, gui: bool = False, client: BulletClient | None = None) -> None:
        self._morph = morph
        self._gui = gui
        self._p = client if client is not None else connect(gui)
        self._cid = self._p._client  # hot paths call pybullet directly: BulletClient adds ~1.5 us a call
        self._urdf = rig_urdf(morph)
        self.clock = TwinClock(self)
        self.odometer = TwinOdometer(self)
        self._lower = np.asarray(morph.lower)
        self._upper = np.asarray(morph.upper)
        self._ticks = tick_limits(self._lower, self._upper)
        n = len(morph.joint_names)
        self._motor_lists = ([AX18_STALL_TORQUE_NM] * n, [POSITION_GAIN] * n, [VELOCITY_GAIN] * n, [0.0] * n)
        self._torque = False
        self.reset()

    # -- world ---------------------------------------------------------------
    @property
    def morphology(self) -> Morphology:
        return self._morph

    @property
    def sim_time(self) -> float:
        return self._steps / PHYSICS_HZ

    def reset(self, q0: np.ndarray | None = None) -> None:
        """Rebuild the world with the joints at ``q0`` (rad, default 0) and the beam level, at rest."""
        p = self._p
        p.resetSimulation()
        p.setGravity(0.0, 0.0, -9.81)
        p.setTimeStep(1.0 / PHYSICS_HZ)
        p.setPhysicsEngineParameter(numSolverIterations=50, deterministicOverlappingPairs=1)
        plane = p.createCollisionShape(pybullet.GEOM_PLANE)
        self._ground = p.createMultiBody(0, plane)
        p.changeDynamics(self._ground, -1, lateralFriction=FOOT_FRICTION)
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="hilgait_rig_")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(self._urdf)
            self._body = p.loadURDF(path, useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        finally:
            os.unlink(path)
        index = {p.getJointInfo(self._body, j)[1].decode(): j for j in range(p.getNumJoints(self._body))}
        self._hub = [index[n] for n in HUB_JOINTS]
        self._joints = [index[n] for n in self._morph.joint_names]
        for j in range(-1, p.getNumJoints(self._body)):
            p.changeDynamics(self._body, j, lateralFriction=FOOT_FRICTION, linearDamping=0.0, angularDamping=0.0)
        for j in self._joints:
            p.changeDynamics(self._body, j, jointDamping=SERVO_DAMPING)
        # The hub axes are free: replace PyBullet's default velocity motors by bearing friction.
        p.setJointMotorControl2(self._body, self._hub[0], pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=HUB_FRICTION_NM)
        p.setJointMotorControl2(self._body, self._hub[1], pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0)
        q0 = np.zeros(len(self._joints)) if q0 is None else np.clip(np.asarray(q0, dtype=float), self._lower, self._upper)
        for j, q in zip(self._joints, q0):
            p.resetJointState(self._body, j, float(q), 0.0)
        self._steps = 0
        self._sampled_at = -1
        self._goal = quantize_within(q0, *self._ticks)
        self._apply_motors()

    def step_until(self, t: float) -> None:
        """Advance physics until ``sim_time >= t`` (to the nearest physics step)."""
        n = math.ceil(t * PHYSICS_HZ - 1e-9) - self._steps
        step, cid = pybullet.stepSimulation, self._cid
        for _ in range(n):
            step(physicsClientId=cid)
        self._steps += max(n, 0)

    def _sample(self) -> list[tuple]:
        """Hub and joint states at the current step: one PyBullet call, cached until the next step."""
        if self._sampled_at != self._steps:
            self._states = pybullet.getJointStates(self._body, self._hub + self._joints, physicsClientId=self._cid)
            self._sampled_at = self._steps
        return self._states

    def hub_angles(self) -> tuple[float, float]:
        """(yaw, pitch) of the beam at the hub, rad; yaw unwrapped (the joint is continuous)."""
        states = self._sample()
        return states[0][0], states[1][0]

    # -- Robot ---------------------------------------------------------------
    def __enter__(self) -> TwinRobot:
        self._torque = True
        self._apply_motors()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self._torque = False
        self._apply_motors()

    def close(self) -> None:
        self._p.disconnect()

    @property
    def torque_enabled(self) -> bool:
        return self._torque

    def read(self) -> JointState:
        q, qd, _, tau = zip(*self._sample()[len(HUB_JOINTS) :])
        return JointState(t=self.sim_time, position=np.rint(np.array(q) / AX18_TICK_RAD) * AX18_TICK_RAD, velocity=np.array(qd), effort=np.array(tau))

    def write(self, targets: np.ndarray) -> None:
        targets = np.asarray(targets, dtype=float)
        if targets.shape != self._goal.shape or not np.isfinite(targets).all():
            raise ValueError(f"targets must be {len(self._joints)} finite angles in rad ({', '.join(self._morph.joint_names)}); got {targets!r}")
        self._goal = quantize_within(targets, *self._ticks)
        self._apply_motors()

    def _apply_motors(self) -> None:
        forces, kp, kd, zeros = self._motor_lists
        if self._torque:
            pybullet.setJointMotorControlArray(
                self._body, self._joints, pybullet.POSITION_CONTROL, targetPositions=self._goal.tolist(),
                forces=forces, positionGains=kp, velocityGains=kd, physicsClientId=self._cid,
            )
        else:
            # Torque off: no holding torque; the gearbox's damping (set in reset) still resists motion.
            pybullet.setJointMotorControlArray(
                self._body, self._joints, pybullet.VELOCITY_CONTROL, targetVelocities=zeros, forces=zeros, physicsClientId=self._cid
            )
