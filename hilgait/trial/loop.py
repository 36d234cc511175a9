"""Run one gait on any ``Robot`` and measure it: the synchronous trial loop.

The loop ticks at ``tick_hz`` on the robot's clock: read joints and hub,
write the next targets, sleep until the next tick. Targets are precomputed
for every tick (the gait is a pure function of time). A trial starts with an
unscored warm-up of ``warmup_periods``; then ``periods`` periods are scored by
Eq. 2 (``hilgait.trial.fitness``). Given a ``TickRecorder``, the loop logs
every tick into it (``hilgait.trial.log``), as the asyncio runner does.
"""

from __future__ import annotations

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.robot.interface import Odometer, Robot
from hilgait.trial.log import TickRecorder
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult, at_ticks, result_from_ticks


def run_trial(robot: Robot, odometer: Odometer, genome: object, config: TrialConfig = TrialConfig(), recorder: TickRecorder | None = None) -> TrialResult:
    """Walk ``genome`` on ``robot`` (already entered) and score it from ``odometer``; log every tick into ``recorder`` if given."""
    n = config.ticks_per_period
    total = (config.warmup_periods + config.periods) * n
    times = np.arange(total + 1) / config.tick_hz
    traj = joint_trajectory(genome, robot.morphology, times, config.timing)
    scored = joint_trajectory(genome, robot.morphology, times[config.warmup_periods * n : -1], config.timing)
    positions = np.empty((total + 1, traj.q.shape[1]))
    read_t = np.empty_like(positions)  # s, when each position was read (NaN position: not read in that tick)
    arc = np.empty(total + 1)
    pitch = np.empty(total + 1)
    clock = robot.clock
    t0 = clock.now()
    if recorder is not None:
        recorder.start(t0)
    for k in range(total + 1):
        state = robot.read()
        positions[k] = state.position
        read_t[k] = state.t if state.read_t is None else state.read_t
        hub = odometer.read()
        arc[k], pitch[k] = hub.arc, hub.pitch
        if recorder is not None:
            recorder.read(k, state.t, state.position, state.t if state.read_t is None else state.read_t, state.effort)
            recorder.hub(k, hub.t, hub.arc, hub.sigma, hub.pitch)
        if k < total:
            if recorder is not None:
                recorder.wrote(k, clock.now(), traj.q[k + 1])
            robot.write(traj.q[k + 1])
            clock.sleep_until(t0 + times[k + 1])
    return result_from_ticks(config, at_ticks(positions, read_t, t0 + times), arc, pitch, scored.clamped)
