"""The twin's servo: the AX-18A's tick grid, and its ``ax18`` law (the compliance law as a torque per joint each physics step).

Pure of PyBullet: ``TwinRobot`` (``sim_twin.twin``) feeds it the joints' angles
every step and applies the torques it returns.
"""

from __future__ import annotations

import math

import numpy as np

from hilgait.morphology import AX18_TICK_RAD
from hilgait.sim_twin.physics import AX18Servo


def tick_limits(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first and last whole tick inside each joint's limits."""
    return np.ceil(np.asarray(lower) / AX18_TICK_RAD - 1e-9), np.floor(np.asarray(upper) / AX18_TICK_RAD + 1e-9)


def quantize_within(q: np.ndarray, lo_ticks: np.ndarray, hi_ticks: np.ndarray) -> np.ndarray:
    """Round to the nearest tick, clamped to the ticks inside the limits (any input, even huge)."""
    # minimum/maximum rather than np.clip: same result, a third of the call overhead on the hot path
    return np.minimum(np.maximum(np.rint(np.asarray(q, dtype=float) / AX18_TICK_RAD), lo_ticks), hi_ticks) * AX18_TICK_RAD


class AX18Law:
    """The AX-18A's compliance law, as a torque per joint each physics step (``servo = "ax18"``).

    With e the error the servo acts on, in ticks of 0.29 deg (``physics.AX18Servo``):
      tau = 0                                                        |e| <= margin
      tau = sign(e) L min(1, punch + (1 - punch) (|e| - margin) / slope)   otherwise
    L the torque limit (commanded, times the trial's warmth factor). The joint's damping
    b = tau_stall / w0 stays on, so the net torque is tau - b qd: at full command L (1 - qd / w0) for
    L = stall, the torque-speed line (a PWM-limited DC motor: a lower limit lowers the no-load speed too).

    The error: e = g - q where
    * g is the goal as the servo sees it ``latency_s`` after it was written (a short history of
      (sim time, goal) is kept), moved towards at most ``speed_limit`` rad/s (the moving-speed
      register as a ramped set point; inf = no ramp);
    * backlash (a stateless model): the gearbox's gap of ``backlash_deg`` is a dead zone between
      motor and horn, so the error the motor can act on is reduced by up to half the gap,
      e_seen = sign(e) max(|e| - backlash / 2, 0). Inside it the horn is free (but for the
      damping), so it wanders +/- backlash / 2 under a changing load. No hysteresis is modelled:
      at servo speeds the motor crosses a 1-degree gap in ~1.5 ms, under one physics step. (So it
      acts as a margin wider by backlash / 2: a fit cannot tell the two apart.)
    Torque enable and torque limit take effect at once; only goals are late.

    The gear's dry (Coulomb) friction F = ``gear_coulomb_nm``, torque on or off (``friction``, per joint):
      tau_f = -F sign(qd)                                            the horn moving
      |tau_f| <= F, qd = 0                                            stuck, while the rest of the joint's torques
                                                                      (drive, gravity, contact) sum to at most F
    so a drive torque below F moves nothing: what a real gear does to a small error, which the stateless
    backlash above could only mimic as a wider margin. Not an explicit torque: -F sign(qd) at 240 Hz would
    chatter about qd = 0 instead of sticking, so PyBullet's velocity motor (target 0, at most F) holds it,
    a constraint solved with the contacts, as the hub's bearings are (``TwinRobot._hub_bearings``).
    """

    def __init__(self, servo: AX18Servo, n: int) -> None:
        self.margin = servo.compliance_margin_ticks
        self.slope = servo.compliance_slope_ticks
        self.punch = servo.punch_fraction
        self.half_gap = math.radians(servo.backlash_deg) / 2.0
        self.latency = servo.latency_s
        self.friction = [float(servo.gear_coulomb_nm)] * n  # N m, the most each gear resists motion with (tau_f)
        self.tau = np.zeros(n)  # the torque applied in the last step, N m (what the servo reports as load)
        self.reset(np.zeros(n))

    def reset(self, goal: np.ndarray) -> None:
        self._history: list[tuple[float, np.ndarray]] = [(-math.inf, goal.copy())]
        self.setpoint = goal.copy()
        self.tau = np.zeros_like(self.tau)

    def commanded(self, t: float, goal: np.ndarray) -> None:
        """A goal written at sim time ``t``."""
        if self.latency > 0.0:
            self._history.append((t, goal.copy()))
        else:
            self._history = [(t, goal.copy())]

    def goal_at(self, t: float) -> np.ndarray:
        """The goal in force at the servo at sim time ``t``: the last one written at or before ``t - latency_s``."""
        h = self._history
        cut = t - self.latency + 1e-9
        k = 0
        while k + 1 < len(h) and h[k + 1][0] <= cut:
            k += 1
        if k:
            del h[:k]
        return h[0][1]

    def torque(self, t: float, q: np.ndarray, enabled: np.ndarray, limit: np.ndarray, speed_limit: np.ndarray, dt: float) -> np.ndarray:
        goal = self.goal_at(t)
        if np.isinf(speed_limit).all():
            self.setpoint = goal
        else:  # the set point ramps from where a limp joint is when its torque comes on
            step = speed_limit * dt
            start = np.where(enabled, self.setpoint, q)
            self.setpoint = start + np.clip(goal - start, -step, step)
        e = self.setpoint - q
        seen = np.maximum(np.abs(e) - self.half_gap, 0.0) / AX18_TICK_RAD  # ticks
        frac = np.where(seen > self.margin, np.minimum(self.punch + (1.0 - self.punch) * (seen - self.margin) / self.slope, 1.0), 0.0)
        self.tau = np.where(enabled, np.sign(e) * frac * limit, 0.0)
        return self.tau
