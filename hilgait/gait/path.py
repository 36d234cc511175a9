"""The foot path of one leg over the gait cycle (Sec. 3.2).

Phase 0 is touchdown. In the ground state (phase < duty) the foot moves in a
straight line along the ground from touchdown to liftoff; in the lift state it
follows the cubic Bezier liftoff -> liftoff_control -> touchdown_control ->
touchdown. The ground line is ``stance_height`` below the hip.
"""

from __future__ import annotations

import numpy as np

from hilgait.gait.genome import GaitParams


def bezier3(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Cubic Bezier at parameters ``s`` in [0, 1]; points are (2,), result (len(s), 2).

    B(s) = (1-s)^3 P0 + 3 (1-s)^2 s P1 + 3 (1-s) s^2 P2 + s^3 P3
    """
    s = np.asarray(s, dtype=float)[:, None]
    u = 1.0 - s
    return u**3 * p0 + 3.0 * u**2 * s * p1 + 3.0 * u * s**2 * p2 + s**3 * p3


def foot_path(params: GaitParams, phase: np.ndarray, stance_height: float, duty: float) -> tuple[np.ndarray, np.ndarray]:
    """Foot targets (x, y) in m at gait phases in [0, 1), and the lift-state progress.

    Returns ``xy`` of shape (n, 2) and ``lift`` of shape (n,): NaN in the
    ground state, the Bezier parameter s in [0, 1) in the lift state.
    """
    phase = np.mod(np.asarray(phase, dtype=float), 1.0)
    ground = phase < duty
    xy = np.empty((phase.shape[0], 2))
    # Ground state: x(phase) = td + (lo - td) * phase / duty, y = stance height.
    a = phase[ground] / duty
    xy[ground, 0] = params.touch_down_x + (params.lift_off_x - params.touch_down_x) * a
    xy[ground, 1] = stance_height
    s = (phase[~ground] - duty) / (1.0 - duty)
    xy[~ground] = bezier3(
        np.array([params.lift_off_x, stance_height]),
        np.array([params.lift_off_control_x, params.lift_off_control_y]),
        np.array([params.touch_down_control_x, params.touch_down_control_y]),
        np.array([params.touch_down_x, stance_height]),
        s,
    )
    lift = np.full(phase.shape[0], np.nan)
    lift[~ground] = s
    return xy, lift
