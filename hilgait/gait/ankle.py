"""The active ankle's kick, Eq. 1 of the paper.

Eq. 1 reads ``amount * u^2 * exp(1 - u^2)`` with ``u = (speed - offset) / 3``.
Read literally it does not depend on time, so we read it as a pulse in the
time ``tau`` since the kick starts:

    u = speed * tau / amount          (so the peak, u = 1, comes at tau = amount / speed:
                                       ``speed`` is the mean extension rate, rad/s)
    kick(tau) = amount * u^2 * exp(1 - u^2),   tau >= 0;  0 before the start

(the paper's "/3" only rescales u and is absorbed here). The kick starts
``offset`` x the lift-state duration after liftoff, so every offset in
[0, 100%] falls in the lift state. To return the foot to parallel at the end of
the lift state without a step at touchdown, the kick is tapered to 0 over the
last ``taper`` fraction of the lift state with a smoothstep.
"""

from __future__ import annotations

import numpy as np


def kick(tau: np.ndarray, amount: float, speed: float) -> np.ndarray:
    """Eq. 1: plantarflexion in rad at times ``tau`` (s) since the kick started."""
    tau = np.asarray(tau, dtype=float)
    if amount <= 0.0 or speed <= 0.0:
        return np.zeros_like(tau)
    # speed / amount overflows for a vanishing amount; past u = 30 the pulse is 0 to machine precision.
    rate = min(speed / amount, 1e9)
    u = np.minimum(np.maximum(tau, 0.0) * rate, 30.0)
    return amount * u**2 * np.exp(1.0 - u**2)


def lift_kick(s: np.ndarray, lift_duration: float, amount: float, speed: float, offset: float, taper: float = 0.2) -> np.ndarray:
    """The kick over lift-state progress ``s`` in [0, 1) (NaN = ground state -> 0)."""
    s = np.asarray(s, dtype=float)
    in_lift = np.isfinite(s)
    s0 = np.where(in_lift, s, 0.0)
    tau = (s0 - offset) * lift_duration
    k = kick(tau, amount, speed)
    # smoothstep taper w(r) = 3r^2 - 2r^3, r = (1 - s) / taper, clipped to [0, 1]
    r = np.clip((1.0 - s0) / taper, 0.0, 1.0)
    return np.where(in_lift, k * (3.0 * r**2 - 2.0 * r**3), 0.0)
