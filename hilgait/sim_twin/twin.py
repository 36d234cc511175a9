"""``TwinRobot``: the rig in PyBullet, behind the same ``Robot`` interface as the hardware.

Every physical constant comes from a ``TwinPhysics`` (``hilgait.sim_twin.physics``;
the default, ``TwinPhysics()``, is the ``stiff`` servo law and the rig's nominal constants). Servos are AX-18As under one of
two laws: ``stiff``, PyBullet's position motor capped at the torque limit
(1.8 N m), or ``ax18``, the servo's own compliance law as a torque each
physics step (``AX18Law``). Both have the DC motor's torque-speed line
(no-load speed 10.2 rad/s, from the joint damping), goals and readings
quantized to the AX's 0.29-degree tick. Physics runs at 240 Hz; the twin's
``clock`` advances physics when the runner sleeps, so a trial runs as fast as
the CPU allows. Each ``TwinRobot`` owns its own ``BulletClient`` (DIRECT by
default), so twins in one process never share state; ``reset`` rebuilds the
world from scratch, which makes every episode bit-for-bit repeatable.

A "reality" physics (``physics.variation`` with spreads) walks each trial
differently: every ``reset`` is a new trial, numbered, and draws that trial's
ground friction, hub friction and servo warmth from a stream seeded by
``(variation.seed, trial)``; reading noise comes from a stream of the same
pair. The same trial number gives the same draws in any process.

``write`` sets goals only; ``command`` also sets each servo's torque enable,
torque limit and speed cap (the registers a bus write sets; the virtual rig
drives it from its bus). A ``StepHook`` runs code around every physics step
(time physics, apply a servo law's torques, sample joints at their own times)
without subclassing the twin.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from hilgait.morphology import AX18_STALL_TORQUE_NM, AX18_TICK_RAD, Morphology
from hilgait.robot.interface import HubReading, JointState
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.servo_law import AX18Law, quantize_within, tick_limits
from hilgait.sim_twin.trial_draw import NOISE_STREAM, TrialDraw, draw_trial
from hilgait.sim_twin.urdf import HUB_JOINTS, rig_urdf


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
LIFT_M = 1.0  # the bench's world: the floor this far below its walking height (no foot reaches it)
HUB_LOCK_NM = 1.0e3  # ... and the hub's axes held by velocity motors this strong (a locked hub)
# A DC motor's torque falls linearly with speed, tau = tau_stall (1 - w / w0): the same as a
# stall-torque-limited motor plus viscous damping b = tau_stall / w0 (0.18 N m s/rad, the default
# ``physics.servo_model.damping_nm_s``). PyBullet's joint damping gives that curve for free, so
# unloaded servos top out at the AX-18's 10.2 rad/s, under either servo law.


def _per_joint(value: object, n: int, what: str, ok: Callable[[np.ndarray], bool]) -> np.ndarray:
    """One entry per joint from one value or ``n`` of them; ``ValueError`` unless ``ok`` holds."""
    a = np.asarray(value)
    if a.shape not in ((), (n,)) or not ok(a):
        raise ValueError(f"{what} must be one value or {n}, one per joint; got {value!r}")
    dtype = bool if a.dtype == bool else float
    return np.full(n, a, dtype=dtype) if a.ndim == 0 else a.astype(dtype)  # a copy: the caller's array may change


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


StepFn = Callable[[float], None]


@dataclass(frozen=True, eq=False)
class StepHook:
    """Code run around every physics step: ``before(t)`` ahead of the step from sim time ``t`` (a servo
    law sets that step's torques), ``after(t)`` once physics reached ``t`` (a sampler reads joints)."""

    before: StepFn | None = None
    after: StepFn | None = None


@dataclass(frozen=True, eq=False)
class JointCommand:
    """What every servo is told, in the morphology's joint order: the registers a bus write sets."""

    goal: np.ndarray  # rad, on the tick grid inside the joint limits
    enabled: np.ndarray  # bool, torque enable per servo
    torque_limit: np.ndarray  # N m, the most each servo may push (an AX-18 stalls at 1.8)
    speed_limit: np.ndarray  # rad/s, goal-seeking speed cap; inf: the motor's torque-speed line alone


class TwinRobot:
    """The PyBullet rig as a ``Robot``; torque is on only inside ``with`` (or per servo by ``command``).

    ``physics``: every constant of the rig (``TwinPhysics()``: the default twin, fingerprinted in tests/test_twin_physics.py). ``lifted``: the
    bench's world (``twin record --bench``): the robot lifted ``LIFT_M`` off the floor, the hub locked.
    """

    def __init__(
        self, morph: Morphology, physics: TwinPhysics = TwinPhysics(), gui: bool = False, client: BulletClient | None = None, lifted: bool = False,
    ) -> None:
        if not isinstance(physics, TwinPhysics):
            raise TypeError(f"physics must be a TwinPhysics, got {physics!r}")
        self._lifted = bool(lifted)
        self._morph = morph
        self._physics = physics
        self._gui = gui
        self._p = client if client is not None else connect(gui)
        self._cid = self._p._client  # hot paths call pybullet directly: BulletClient adds ~1.5 us a call
        self._urdf = rig_urdf(morph, physics.masses, physics.servo_model.armature_kg_m2)
        self._stiff = physics.servo == "stiff"
        self._law = None if self._stiff else AX18Law(physics.ax18, len(morph.joint_names))
        self._noise_rad = physics.noise.position_ticks * AX18_TICK_RAD
        self._trial = -1
        self.clock = TwinClock(self)
        self.odometer = TwinOdometer(self)
        self._lower = np.asarray(morph.lower)
        self._upper = np.asarray(morph.upper)
        self._ticks = tick_limits(self._lower, self._upper)
        n = len(morph.joint_names)
        self._enabled = np.zeros(n, dtype=bool)
        self._torque_limit = np.full(n, AX18_STALL_TORQUE_NM)
        self._speed_limit = np.full(n, math.inf)
        self._hooks: tuple[StepHook, ...] = ()
        self._before: tuple[StepFn, ...] = ()
        self._after: tuple[StepFn, ...] = ()
        self.reset()

    # -- world ---------------------------------------------------------------
    @property
    def morphology(self) -> Morphology:
        return self._morph

    @property
    def physics(self) -> TwinPhysics:
        return self._physics

    @property
    def lifted(self) -> bool:
        """True in the bench's world: lifted off the floor, the hub locked."""
        return self._lifted

    @property
    def trial(self) -> int:
        """The current trial's number (``reset`` starts the next one)."""
        return self._trial

    @property
    def trial_draw(self) -> TrialDraw:
        """What the current trial drew (factors of 1 on a rig without variation)."""
        return self._draw

    @property
    def sim_time(self) -> float:
        return self._steps / PHYSICS_HZ

    def reset(self, q0: np.ndarray | None = None, trial: int | None = None) -> None:
        """Rebuild the world with the joints at ``q0`` (rad, default 0) and the beam level, at rest;
        goals move to ``q0``, torque enables and limits stay as commanded.

        Each reset is a new trial: number ``trial`` (default: the last one + 1; the world built by
        the constructor is trial 0), which decides a varying rig's draws and reading noise."""
        draw = self._start_trial(trial)
        phys, n = self._physics, len(self._morph.joint_names)
        friction = phys.contact.ground_friction
        p = self._p
        p.resetSimulation()
        p.setGravity(0.0, 0.0, -9.81)
        p.setTimeStep(1.0 / PHYSICS_HZ)
        p.setPhysicsEngineParameter(numSolverIterations=50, deterministicOverlappingPairs=1)
        plane = p.createCollisionShape(pybullet.GEOM_PLANE)
        self._ground = p.createMultiBody(0, plane, basePosition=[0.0, 0.0, -LIFT_M]) if self._lifted else p.createMultiBody(0, plane)
        p.changeDynamics(self._ground, -1, lateralFriction=friction * draw.ground_friction)
        contact = phys.contact
        if contact.contact_stiffness > 0.0:
            p.changeDynamics(self._ground, -1, contactStiffness=contact.contact_stiffness, contactDamping=contact.contact_damping)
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
            p.changeDynamics(self._body, j, lateralFriction=friction, linearDamping=0.0, angularDamping=0.0)
            if contact.contact_stiffness > 0.0:
                p.changeDynamics(self._body, j, contactStiffness=contact.contact_stiffness, contactDamping=contact.contact_damping)
        for j in self._joints:
            p.changeDynamics(self._body, j, jointDamping=phys.servo_model.damping_nm_s)
        self._hub_bearings(draw.hub_friction)
        q0 = np.zeros(len(self._joints)) if q0 is None else np.clip(np.asarray(q0, dtype=float), self._lower, self._upper)
        for j, q in zip(self._joints, q0):
            p.resetJointState(self._body, j, float(q), 0.0)
        self._steps = 0
        self._sampled_at = -1
        self._goal = quantize_within(q0, *self._ticks)
        self._clamp = np.full(len(self._joints), math.inf)  # the speed cap PyBullet holds per joint: inf on a new world
        self._plan: tuple | None = None
        if self._law is not None:
            self._law.reset(self._goal)
            # Torque control: the position motors PyBullet made for every joint become the gear's dry friction
            # (force 0 without it), for good; the law's torques come on top each step.
            pybullet.setJointMotorControlArray(
                self._body, self._joints, pybullet.VELOCITY_CONTROL, targetVelocities=[0.0] * n, forces=self._law.friction, physicsClientId=self._cid
            )
        self._apply_motors()

    def new_trial(self, trial: int | None = None) -> None:
        """Start trial ``trial`` (default: the next) in the world as it is, without rebuilding it: a varying
        rig's new draw of ground friction, hub friction and servo warmth, and a new reading-noise stream
        (the virtual rig calls it between trials, where the robot walks on instead of being rebuilt)."""
        draw = self._start_trial(trial)
        phys, p = self._physics, self._p
        p.changeDynamics(self._ground, -1, lateralFriction=phys.contact.ground_friction * draw.ground_friction)
        self._hub_bearings(draw.hub_friction)
        self._plan = None  # the stiff law's forces carry the warmth factor
        self._apply_motors()

    def _hub_bearings(self, k: float) -> None:
        """The hub's axes: PyBullet's default velocity motors become bearing friction (times this trial's factor ``k``),
        or, lifted on the bench, motors strong enough to hold the hub still (``HUB_LOCK_NM``)."""
        p, hub = self._p, self._physics.hub
        yaw, pitch = (HUB_LOCK_NM, HUB_LOCK_NM) if self._lifted else (hub.yaw_coulomb_nm * k, hub.pitch_coulomb_nm * k)
        p.setJointMotorControl2(self._body, self._hub[0], pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=yaw)
        p.setJointMotorControl2(self._body, self._hub[1], pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=pitch)
        if hub.yaw_viscous_nm_s > 0.0 and not self._lifted:
            p.changeDynamics(self._body, self._hub[0], jointDamping=hub.yaw_viscous_nm_s * k)

    def _start_trial(self, trial: int | None) -> TrialDraw:
        k = self._trial + 1 if trial is None else int(trial)
        if k < 0:
            raise ValueError(f"trial must be >= 0, got {trial}")
        self._trial = k
        phys = self._physics
        self._draw = draw = draw_trial(phys, k, len(self._morph.joint_names))
        self._torque_scale = None if (draw.torque == 1.0).all() else draw.torque
        self._noise = np.random.default_rng([phys.variation.seed, NOISE_STREAM, k]) if self._noise_rad > 0.0 else None
        self._noise_at = -1
        return draw

    def step_until(self, t: float) -> None:
        """Advance physics until ``sim_time >= t`` (to the nearest physics step), running the step hooks
        (and, under the ``ax18`` law, setting each step's servo torques after the hooks' ``before``)."""
        n = math.ceil(t * PHYSICS_HZ - 1e-9) - self._steps
        step, cid = pybullet.stepSimulation, self._cid
        law = self._law
        if not self._hooks and law is None:
            for _ in range(n):
                step(physicsClientId=cid)
            self._steps += max(n, 0)
            return
        for _ in range(n):
            for before in self._before:
                before(self._steps / PHYSICS_HZ)
            if law is not None:
                self._servo_torques(law)
            step(physicsClientId=cid)
            self._steps += 1
            for after in self._after:
                after(self._steps / PHYSICS_HZ)

    def _servo_torques(self, law: AX18Law) -> None:
        """One physics step's torques from the ``ax18`` law, applied to every servo (0 where torque is off)."""
        states = self._sample()[len(HUB_JOINTS) :]
        q = np.fromiter((s[0] for s in states), float, len(states))
        tau = law.torque(self._steps / PHYSICS_HZ, q, self._enabled, self._limit(), self._speed_limit, 1.0 / PHYSICS_HZ)
        pybullet.setJointMotorControlArray(self._body, self._joints, pybullet.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=self._cid)

    def add_step_hook(self, hook: StepHook) -> None:
        """Run ``hook`` around every physics step from now on; ``reset`` keeps it."""
        self._set_hooks((*self._hooks, hook))

    def remove_step_hook(self, hook: StepHook) -> None:
        if not any(h is hook for h in self._hooks):
            raise ValueError(f"{hook!r} is not a step hook of this twin")
        self._set_hooks(tuple(h for h in self._hooks if h is not hook))

    def _set_hooks(self, hooks: tuple[StepHook, ...]) -> None:
        self._hooks = hooks
        self._before = tuple(h.before for h in hooks if h.before is not None)
        self._after = tuple(h.after for h in hooks if h.after is not None)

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
        self.torque_on()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.torque_off()

    def torque_on(self) -> None:
        self.command(self._goal, enabled=True)

    def torque_off(self) -> None:
        self.command(self._goal, enabled=False)

    def close(self) -> None:
        self._p.disconnect()

    @property
    def torque_enabled(self) -> bool:
        """True while any servo's torque is on."""
        return bool(self._enabled.any())

    @property
    def commanded(self) -> JointCommand:
        """What the servos are told now (read-only copies)."""
        arrays = [a.copy() for a in (self._goal, self._enabled, self._torque_limit, self._speed_limit)]
        for a in arrays:
            a.flags.writeable = False
        return JointCommand(*arrays)

    def joint_state(self) -> JointState:
        """Every joint as physics has it now, unquantized: the truth a servo law or a sampler starts from
        (effort: the motor's torque in the last step)."""
        q, qd, _, tau = zip(*self._sample()[len(HUB_JOINTS) :])
        effort = np.array(tau) if self._law is None else self._law.tau.copy()
        return JointState(t=self.sim_time, position=np.array(q), velocity=np.array(qd), effort=effort)

    def read(self) -> JointState:
        """What the servos report: ``joint_state`` with positions on the tick grid (after the reading
        noise of ``physics.noise``, one draw per joint and physics step)."""
        q, qd, _, tau = zip(*self._sample()[len(HUB_JOINTS) :])
        position = np.array(q)
        if self._noise is not None:
            if self._noise_at != self._steps:
                self._noise_draw = self._noise.normal(0.0, self._noise_rad, len(position))
                self._noise_at = self._steps
            position = position + self._noise_draw
        effort = np.array(tau) if self._law is None else self._law.tau.copy()
        return JointState(t=self.sim_time, position=np.rint(position / AX18_TICK_RAD) * AX18_TICK_RAD, velocity=np.array(qd), effort=effort)

    def write(self, targets: np.ndarray) -> None:
        """New goals (rad, clamped to the limits, quantized to ticks); enables and limits stay."""
        self._goal = self._checked_goal(targets)
        self._apply_motors()

    def command(
        self,
        goal: np.ndarray,
        enabled: bool | np.ndarray | None = None,
        torque_limit: float | np.ndarray | None = None,
        speed_limit: float | np.ndarray | None = None,
    ) -> None:
        """Set goals as ``write`` does and, where given (a value or one per joint), torque enable,
        torque limit (N m, default stall) and speed cap (rad/s, default inf); what is not given stays."""
        new_goal, n = self._checked_goal(goal), len(self._joints)  # check everything before changing anything
        on = None if enabled is None else _per_joint(enabled, n, "enabled (bool)", lambda a: a.dtype == bool)
        tau = None if torque_limit is None else _per_joint(
            torque_limit, n, "torque_limit (finite N m >= 0)", lambda a: a.dtype.kind in "iuf" and bool(np.isfinite(a).all() and (a >= 0).all())
        )
        w = None if speed_limit is None else _per_joint(
            speed_limit, n, "speed_limit (rad/s > 0, inf for none)", lambda a: a.dtype.kind in "iuf" and bool((a > 0).all())
        )
        if on is not None or tau is not None or w is not None:
            self._enabled = self._enabled if on is None else on
            self._torque_limit = self._torque_limit if tau is None else tau
            self._speed_limit = self._speed_limit if w is None else w
            self._plan = None
        self._goal = new_goal
        self._apply_motors()

    def _checked_goal(self, targets: np.ndarray) -> np.ndarray:
        targets = np.asarray(targets, dtype=float)
        if targets.shape != self._goal.shape or not np.isfinite(targets).all():
            raise ValueError(f"targets must be {len(self._joints)} finite angles in rad ({', '.join(self._morph.joint_names)}); got {targets!r}")
        return quantize_within(targets, *self._ticks)

    def _apply_motors(self) -> None:
        """The command to PyBullet: an array call per control mode, or a call per joint while a servo's speed cap is
        not the one PyBullet holds: the array call takes no cap, and a joint keeps the last cap it was sent (so once
        sent, the array calls keep it: the same physics bit for bit, ``tests/test_dry_run_speed_paths.py``).
        Under the ``ax18`` law the goal goes to the law (its torques are set every physics step)."""
        if self._law is not None:
            self._law.commanded(self.sim_time, self._goal)
            return
        if self._plan is None:
            self._plan = self._motor_plan()
        if not self._plan:
            self._apply_per_joint()
            return
        on, joints, forces, kp, kd, off, zeros = self._plan
        if joints:
            goal = self._goal.tolist() if on is None else self._goal[on].tolist()
            pybullet.setJointMotorControlArray(
                self._body, joints, pybullet.POSITION_CONTROL, targetPositions=goal,
                forces=forces, positionGains=kp, velocityGains=kd, physicsClientId=self._cid,
            )
        if off:
            # Torque off: no holding torque; the gearbox's damping (set in reset) still resists motion.
            pybullet.setJointMotorControlArray(
                self._body, off, pybullet.VELOCITY_CONTROL, targetVelocities=zeros, forces=zeros, physicsClientId=self._cid
            )

    def _motor_plan(self) -> tuple:
        """The array calls' arguments that change only with enables and limits (``write`` is the hot path);
        empty when a speed cap needs a call per joint (a servo with torque on whose cap PyBullet does not hold yet)."""
        if not np.array_equal(self._clamp[self._enabled], self._speed_limit[self._enabled]):
            return ()
        on = np.flatnonzero(self._enabled)
        joints = np.asarray(self._joints)
        k = len(on)
        gains = self._physics.stiff
        return (
            None if k == len(joints) else on, joints[on].tolist(), self._limit()[on].tolist(),
            [gains.position_gain] * k, [gains.velocity_gain] * k, joints[~self._enabled].tolist(), [0.0] * (len(joints) - k),
        )

    def _limit(self) -> np.ndarray:
        """The torque each servo may push: the commanded limit, times this trial's warmth factor."""
        return self._torque_limit if self._torque_scale is None else self._torque_limit * self._torque_scale

    def _apply_per_joint(self) -> None:
        gains = self._physics.stiff
        for j, goal, on, force, vmax in zip(self._joints, self._goal.tolist(), self._enabled, self._limit().tolist(), self._speed_limit.tolist()):
            if on:
                pybullet.setJointMotorControl2(
                    self._body, j, pybullet.POSITION_CONTROL, targetPosition=goal, force=force,
                    positionGain=gains.position_gain, velocityGain=gains.velocity_gain, maxVelocity=vmax, physicsClientId=self._cid,
                )
            else:
                pybullet.setJointMotorControl2(self._body, j, pybullet.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0, physicsClientId=self._cid)
        self._clamp[self._enabled] = self._speed_limit[self._enabled]
        self._plan = None  # PyBullet holds every cap now: back to the array calls
