"""``OutsideRobot``: the outside rig in MuJoCo, behind the interface the twin offers (``Robot``, and what ``TwinRig`` drives).

Its clock steps MuJoCo (``world.timestep_s``) as the twin's steps PyBullet, so
the same trial loop, the same ``TwinRig`` behind the virtual bus and the same
fast "reality" evaluator walk it. ``reset`` rebuilds the state from scratch
(``mj_resetData``), so a trial depends only on its genome, its start pose,
the rig file and its trial number: the same, bit for bit, on one machine.

A trial draws (``numpy.random.default_rng([variation.seed, 0x0D75, trial])``,
``z ~ N(0, 1)``): floor friction x exp(s z0); every hub friction and the cable
drag x exp(s z1); the supply voltage x (1 + s z2) (every servo's stall torque
and no-load speed); per servo a hot winding, stall torque x (1 - min(s |z|,
0.9)). Reading noise has its own stream, ``[seed, 0x0D76, trial]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.morphology import AX18_STALL_TORQUE_NM, AX18_TICK_RAD, Morphology
from hilgait.robot.interface import HubReading, JointState
from hilgait.sim_twin.outside.mjcf import rig_mjcf
from hilgait.sim_twin.outside.servo import OutsideServo
from hilgait.sim_twin.outside.spec import OutsidePhysics

VARIATION_STREAM = 0x0D75
NOISE_STREAM = 0x0D76
MAX_HEAT_DROP = 0.9
CABLE_SMOOTHING_RAD_S = 0.05  # the cable's dry drag is tanh(w / this): smooth through zero speed


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError:
        raise UserError("the outside rig needs MuJoCo, which is not installed", "pip install 'hilgait[outside]' (or pip install mujoco)") from None
    return mujoco


@dataclass(frozen=True)
class OutsideDraw:
    """What a trial drew: factors on the nominal constants."""

    trial: int
    ground_friction: float
    hub_friction: float
    battery: float
    stall: np.ndarray  # per servo, x stall torque (battery x heat)


def draw_outside(p: OutsidePhysics, trial: int, n: int) -> OutsideDraw:
    v = p.variation
    z = np.random.default_rng([v.seed, VARIATION_STREAM, trial]).standard_normal(3 + n)
    battery = 1.0 + v.battery * float(z[2])
    return OutsideDraw(
        trial, float(np.exp(v.ground_friction * z[0])), float(np.exp(v.hub_friction * z[1])), battery,
        battery * (1.0 - np.minimum(v.servo_heat * np.abs(z[3:]), MAX_HEAT_DROP)),
    )


class OutsideClock:
    def __init__(self, robot: OutsideRobot) -> None:
        self._robot = robot

    def now(self) -> float:
        return self._robot.sim_time

    def sleep_until(self, t: float) -> None:
        self._robot.step_until(t)


class OutsideOdometer:
    """Ground truth: the hub's yaw (unwrapped: the hinge is unlimited) and pitch."""

    def __init__(self, robot: OutsideRobot) -> None:
        self._robot = robot

    def read(self) -> HubReading:
        angle, pitch = self._robot.hub_angles()
        return HubReading(t=self._robot.sim_time, angle=angle, arc=angle * self._robot.morphology.hub_radius, sigma=0.0, pitch=pitch)


class OutsideRobot:
    """The MuJoCo rig as a ``Robot``; torque is on only inside ``with`` (or per servo by ``command``).
    ``lifted``: the bench's world (lifted off the floor, the hub locked)."""

    def __init__(self, morph: Morphology, physics: OutsidePhysics = OutsidePhysics(), lifted: bool = False) -> None:
        mj = self._mj = _mujoco()
        self._morph = morph
        self._physics = physics
        self._lifted = bool(lifted)
        self.model = mj.MjModel.from_xml_string(rig_mjcf(morph, physics, self._lifted))
        self.data = mj.MjData(self.model)
        m = self.model
        joint = lambda name: m.joint(name).id  # noqa: E731
        self._horn_q = np.array([m.jnt_qposadr[joint(n)] for n in morph.joint_names])
        self._horn_v = np.array([m.jnt_dofadr[joint(n)] for n in morph.joint_names])
        self._rotor_q = np.array([m.jnt_qposadr[joint(f"{n}_rotor")] for n in morph.joint_names])
        self._rotor_v = np.array([m.jnt_dofadr[joint(f"{n}_rotor")] for n in morph.joint_names])
        self._yaw_q, self._yaw_v = int(m.jnt_qposadr[joint("hub_yaw")]), int(m.jnt_dofadr[joint("hub_yaw")])
        self._pitch_q, self._pitch_v = int(m.jnt_qposadr[joint("hub_pitch")]), int(m.jnt_dofadr[joint("hub_pitch")])
        self._floor = m.geom("floor").id
        self._blocks = [m.equality(f"{n}_block").id for n in morph.joint_names]
        self._nominal = (m.geom_friction[self._floor, 0], m.dof_frictionloss[self._yaw_v], m.dof_damping[self._yaw_v], m.dof_frictionloss[self._pitch_v])
        self._dt = physics.world.timestep_s
        n = len(morph.joint_names)
        self._servo = OutsideServo(physics.servo, n)
        self._control_steps = max(1, round(1.0 / (physics.servo.control_hz * self._dt)))  # the firmware's loop, in whole steps
        self._lower, self._upper = np.asarray(morph.lower), np.asarray(morph.upper)
        self._lo_ticks = np.ceil(self._lower / AX18_TICK_RAD - 1e-9)
        self._hi_ticks = np.floor(self._upper / AX18_TICK_RAD + 1e-9)
        self._enabled = np.zeros(n, dtype=bool)
        self._torque_limit = np.full(n, AX18_STALL_TORQUE_NM)
        self._speed_limit = np.full(n, math.inf)
        self._noise_rad = physics.noise.position_ticks * AX18_TICK_RAD
        self._trial = -1
        self.clock = OutsideClock(self)
        self.odometer = OutsideOdometer(self)
        self.reset()

    # -- world ---------------------------------------------------------------
    @property
    def morphology(self) -> Morphology:
        return self._morph

    @property
    def physics(self) -> OutsidePhysics:
        return self._physics

    @property
    def lifted(self) -> bool:
        return self._lifted

    @property
    def trial(self) -> int:
        return self._trial

    @property
    def trial_draw(self) -> OutsideDraw:
        return self._draw

    @property
    def sim_time(self) -> float:
        return self._steps * self._dt

    def reset(self, q0: np.ndarray | None = None, trial: int | None = None) -> None:
        """The world from scratch with the joints (horns and rotors) at ``q0`` (default 0), the beam level, at rest; a new trial."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        n = len(self._morph.joint_names)
        q0 = np.zeros(n) if q0 is None else np.clip(np.asarray(q0, dtype=float), self._lower, self._upper)
        d.qpos[self._horn_q] = q0
        d.qpos[self._rotor_q] = q0
        d.eq_active[self._blocks] = 0
        self._steps = 0
        self._goal = self._quantize(q0)
        self._servo.reset(self._goal)
        self._start_trial(trial)
        self._motors()
        mj.mj_forward(m, d)

    def new_trial(self, trial: int | None = None) -> None:
        """Trial ``trial`` (default: the next) where the robot is: a new draw and a new reading-noise stream."""
        self._start_trial(trial)
        self._motors()

    def _start_trial(self, trial: int | None) -> None:
        k = self._trial + 1 if trial is None else int(trial)
        if k < 0:
            raise ValueError(f"trial must be >= 0, got {trial}")
        self._trial = k
        p, m = self._physics, self.model
        n = len(self._morph.joint_names)
        self._draw = draw = draw_outside(p, k, n)
        friction, yaw_coulomb, yaw_viscous, pitch_coulomb = self._nominal
        m.geom_friction[self._floor, 0] = friction * draw.ground_friction
        m.dof_frictionloss[self._yaw_v] = yaw_coulomb * draw.hub_friction
        m.dof_damping[self._yaw_v] = yaw_viscous * draw.hub_friction
        m.dof_frictionloss[self._pitch_v] = pitch_coulomb * draw.hub_friction
        self._cable = p.hub.cable_drag_nm_per_lap * draw.hub_friction
        self._servo.set_trial(draw.stall, np.full(n, draw.battery))
        self._noise = np.random.default_rng([p.variation.seed, NOISE_STREAM, k]) if self._noise_rad > 0.0 else None
        self._noise_at = -1

    def step_until(self, t: float) -> None:
        """Advance MuJoCo until ``sim_time >= t`` (to the nearest step); the servos' loop runs every ``control_steps`` steps."""
        mj, m, d = self._mj, self.model, self.data
        target = math.ceil(t / self._dt - 1e-9)
        while self._steps < target:
            if self._steps >= self._next_update:
                self._control()
            n = min(self._next_update, target) - self._steps
            mj.mj_step(m, d, n)
            self._steps += n

    def _control(self) -> None:
        """The firmware's loop: each servo's duty from its (late) goal and its pot; the hub cable's drag for the next period."""
        d = self.data
        self._next_update = self._steps + self._control_steps
        d.ctrl[:] = self._servo.update(self.sim_time, self._control_steps * self._dt, d.qpos[self._horn_q], self._enabled, self._speed_limit)
        if self._cable > 0.0:
            laps = abs(d.qpos[self._yaw_q]) / (2.0 * math.pi)
            d.qfrc_applied[self._yaw_v] = -self._cable * laps * math.tanh(d.qvel[self._yaw_v] / CABLE_SMOOTHING_RAD_S)

    def _motors(self) -> None:
        """Torque enables and limits (and this trial's motors) into MuJoCo's actuators: they act from the next step."""
        m = self.model
        gain, bias, cap = self._servo.actuator(self._enabled, self._torque_limit)
        m.actuator_gainprm[:, 0] = gain
        m.actuator_biasprm[:, 2] = bias
        m.actuator_forcerange[:, 0] = -cap
        m.actuator_forcerange[:, 1] = cap
        self._next_update = self._steps  # the loop runs again at once (a torque-off is not held for a period)

    def hub_angles(self) -> tuple[float, float]:
        d = self.data
        return float(d.qpos[self._yaw_q]), float(d.qpos[self._pitch_q])

    def rotor_angles(self) -> np.ndarray:
        """Each servo's rotor as seen at the horn (rad): the gear's play is ``horn - rotor``, within +/- half the backlash."""
        return self.data.qpos[self._rotor_q].copy()

    def block(self, index: int) -> None:
        """Lock servo ``index``'s horn where it is (a jammed joint), until ``reset``."""
        m, d = self.model, self.data
        eq = self._blocks[int(index)]
        m.eq_data[eq, 0] = d.qpos[self._horn_q[int(index)]]
        d.eq_active[eq] = 1

    # -- Robot ---------------------------------------------------------------
    def __enter__(self) -> OutsideRobot:
        self.torque_on()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.torque_off()

    def torque_on(self) -> None:
        self.command(self._goal, enabled=True)

    def torque_off(self) -> None:
        self.command(self._goal, enabled=False)

    def close(self) -> None:
        """Nothing to release (MuJoCo's model and data are freed with the object); kept for the twin's interface."""

    @property
    def torque_enabled(self) -> bool:
        return bool(self._enabled.any())

    def joint_state(self) -> JointState:
        """The horns as MuJoCo has them now, unquantized (effort: the motor torque of the last step)."""
        d = self.data
        return JointState(t=self.sim_time, position=d.qpos[self._horn_q].copy(), velocity=d.qvel[self._horn_v].copy(), effort=self.data.actuator_force.copy())

    def read(self) -> JointState:
        """What the servos report: the horns' pots on the tick grid (after the reading noise), speeds, the motor torque as load."""
        state = self.joint_state()
        position = state.position
        if self._noise is not None:
            if self._noise_at != self._steps:
                self._noise_draw = self._noise.normal(0.0, self._noise_rad, len(position))
                self._noise_at = self._steps
            position = position + self._noise_draw
        return JointState(t=state.t, position=np.rint(position / AX18_TICK_RAD) * AX18_TICK_RAD, velocity=state.velocity, effort=state.effort)

    def write(self, targets: np.ndarray) -> None:
        """New goals (rad, clamped to the limits, on the tick grid); enables and limits stay."""
        self._goal = self._checked(targets)
        self._servo.commanded(self.sim_time, self._goal)

    def command(
        self, goal: np.ndarray, enabled: bool | np.ndarray | None = None, torque_limit: float | np.ndarray | None = None,
        speed_limit: float | np.ndarray | None = None,
    ) -> None:
        """Goals as ``write``, and where given (one value or one per joint) torque enable, torque limit (N m) and speed cap (rad/s)."""
        new_goal, n = self._checked(goal), len(self._goal)
        on = None if enabled is None else np.broadcast_to(np.asarray(enabled, dtype=bool), (n,)).copy()
        tau = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, dtype=float), (n,)).copy()
        w = None if speed_limit is None else np.broadcast_to(np.asarray(speed_limit, dtype=float), (n,)).copy()
        if tau is not None and not (np.isfinite(tau).all() and (tau >= 0).all()):
            raise ValueError(f"torque_limit must be finite N m >= 0, got {torque_limit!r}")
        if w is not None and not (w > 0).all():
            raise ValueError(f"speed_limit must be rad/s > 0 (inf for none), got {speed_limit!r}")
        self._enabled = self._enabled if on is None else on
        self._torque_limit = self._torque_limit if tau is None else tau
        self._speed_limit = self._speed_limit if w is None else w
        self._goal = new_goal
        self._servo.commanded(self.sim_time, self._goal)
        if on is not None or tau is not None or w is not None:
            self._motors()

    def _checked(self, targets: np.ndarray) -> np.ndarray:
        targets = np.asarray(targets, dtype=float)
        if targets.shape != (len(self._morph.joint_names),) or not np.isfinite(targets).all():
            raise ValueError(f"targets must be {len(self._morph.joint_names)} finite angles in rad ({', '.join(self._morph.joint_names)}); got {targets!r}")
        return self._quantize(targets)

    def _quantize(self, q: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(np.rint(q / AX18_TICK_RAD), self._lo_ticks), self._hi_ticks) * AX18_TICK_RAD
