"""The outside rig's servo: a P controller on the horn's pot driving a current-limited DC motor (not the twin's ``ax18`` law).

Per servo, every ``1 / control_hz`` (the firmware's loop, rounded to whole
physics steps; the duty is held in between), with the goal as it arrives
``latency_s`` after it is written and moved towards at most the
moving-speed register's speed:

    e    = goal - q_pot                    (q_pot: the horn's angle on the 0.29-degree tick grid)
    duty = clip(sign(e) max(|e| - deadband, 0) / full_duty_error, -1, 1)

and every physics step, inside MuJoCo (a ``general`` actuator on the rotor
joint: gain ``tau_stall``, velocity bias ``-tau_stall / w0``, force range the
current cap):

    tau = clip(duty tau_stall - (tau_stall / w0) w_rotor, -I_lim, I_lim)

(the PWM voltage against the back-EMF of the rotor's speed, through the
winding resistance; ``I_lim`` the firmware's current cap as torque, scaled by
the torque-limit register). Under load the horn stands off its goal by
``tau_load / tau_stall x full_duty_error`` plus half the backlash; torque off
is no duty and no braking (the bridge coasts: no back-EMF term, no force):
only the gear's friction holds.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from hilgait.morphology import AX18_STALL_TORQUE_NM, AX18_TICK_RAD
from hilgait.sim_twin.outside.spec import Servo


class OutsideServo:
    """The controller of ``n`` servos; ``actuator`` gives the motor's MuJoCo constants for this trial's stall torque and speed."""

    def __init__(self, spec: Servo, n: int) -> None:
        self.spec = spec
        self.n = n
        self.full = math.radians(spec.full_duty_error_deg)
        self.dead = math.radians(spec.deadband_deg)
        self.stall = np.full(n, spec.stall_torque_nm)
        self.w0 = np.full(n, spec.no_load_speed_rad_s)
        self.reset(np.zeros(n))

    def set_trial(self, stall_factor: np.ndarray, speed_factor: np.ndarray) -> None:
        """This trial's motors: stall torque and no-load speed times these factors (battery, a hot winding)."""
        self.stall = self.spec.stall_torque_nm * stall_factor
        self.w0 = self.spec.no_load_speed_rad_s * speed_factor

    def reset(self, goal: np.ndarray) -> None:
        self._history: deque[tuple[float, np.ndarray]] = deque([(-math.inf, np.array(goal, dtype=float))])
        self.setpoint = np.array(goal, dtype=float)
        self.duty = np.zeros(self.n)

    def commanded(self, t: float, goal: np.ndarray) -> None:
        """A goal written at sim time ``t``."""
        self._history.append((t, np.array(goal, dtype=float)))

    def goal_at(self, t: float) -> np.ndarray:
        """The goal in force at the servo at ``t``: the last one written at or before ``t - latency_s``."""
        h, cut = self._history, t - self.spec.latency_s + 1e-12
        while len(h) > 1 and h[1][0] <= cut:
            h.popleft()
        return h[0][1]

    def update(self, t: float, period: float, q_horn: np.ndarray, enabled: np.ndarray, speed_limit: np.ndarray) -> np.ndarray:
        """One pass of the firmware's loop at ``t`` (the next one ``period`` later): the duty per servo, held until then."""
        goal = self.goal_at(t)
        start = np.where(enabled, self.setpoint, q_horn)  # a limp servo's set point is where its horn is
        step = speed_limit * period  # inf: no ramp
        self.setpoint = start + np.minimum(np.maximum(goal - start, -step), step)
        e = self.setpoint - np.rint(q_horn / AX18_TICK_RAD) * AX18_TICK_RAD
        duty = np.minimum(np.maximum(np.abs(e) - self.dead, 0.0) / self.full, 1.0)
        self.duty = np.where(enabled, np.copysign(duty, e), 0.0)
        return self.duty

    def actuator(self, enabled: np.ndarray, limit_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(gain, velocity bias, force cap) per motor: tau = clip(gain duty + bias w_rotor, -cap, cap); all 0 where torque is off.
        ``limit_nm``: the torque-limit register as N m of the AX-18's 1.8 (the cap is the current limit scaled by it)."""
        on = enabled.astype(float)
        cap = self.spec.current_limit_nm * np.asarray(limit_nm) / AX18_STALL_TORQUE_NM
        return self.stall * on, -self.stall / self.w0 * on, cap * on
