"""How fast the twin evaluates gaits, and what the controller costs on top of raw physics.

Measured, not asserted: ``hilgait bench twin`` prints these numbers and
docs/benchmarks.md records them. The controller's overhead is measured on the
very same walk: the share of the evaluation's wall time spent inside physics
steps (1.0 = the controller, IK, reads and writes cost nothing). Raw stepping of
the standing model is printed beside it for reference: standing and walking
contacts cost different amounts, so the two are not a like-for-like ratio.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.twin import PHYSICS_HZ, StepHook, TwinRobot
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig


@dataclass(frozen=True)
class TwinSpeed:
    morphology: str
    evals_per_s: float  # full evaluations (world rebuild + warm-up + 12 periods) per second, one core
    real_time_factor: float  # simulated seconds per wall second during evaluation
    physics_share: float  # time inside stepSimulation / whole evaluation: 1 - controller overhead
    raw_steps_per_s: float  # physics steps per second of the same model standing, no controller at all
    loop_steps_per_s: float  # physics steps per second of the whole evaluation loop


class _PhysicsTimer:
    """Adds up the wall time inside physics steps, from a step hook on either side of each."""

    def __init__(self) -> None:
        self.physics_s = 0.0
        self._start = 0.0
        self.hook = StepHook(before=self._before, after=self._after)

    def _before(self, t: float) -> None:
        self._start = time.perf_counter()

    def _after(self, t: float) -> None:
        self.physics_s += time.perf_counter() - self._start


def measure(name: str, repeats: int = 5, config: TrialConfig = TrialConfig(), physics: TwinPhysics = TwinPhysics()) -> TwinSpeed:
    """The twin's speed for ``name`` on ``physics`` (the ``ax18`` law sets torques every physics step: it costs a little)."""
    morph = morphology(name)
    genome = default_genome(morph)
    sim_s = (config.periods + config.warmup_periods) * config.timing.period
    steps = round(sim_s * PHYSICS_HZ)
    q0 = joint_trajectory(genome, morph, np.zeros(1), config.timing).q[0]
    twin = TwinRobot(morph, physics)
    full, share, raw = [], [], []
    try:
        for _ in range(repeats + 1):  # the first round warms caches and is dropped
            timer = _PhysicsTimer()
            twin.add_step_hook(timer.hook)
            t = time.perf_counter()
            twin.reset(q0)
            with twin:
                run_trial(twin, twin.odometer, genome, config)
            full.append(time.perf_counter() - t)
            twin.remove_step_hook(timer.hook)
            share.append(timer.physics_s / full[-1])
            twin.reset(q0)
            t = time.perf_counter()
            with twin:
                twin.step_until(steps / PHYSICS_HZ)  # no hook: raw stepping
            raw.append(time.perf_counter() - t)
    finally:
        twin.close()
    best = int(np.argmin(full[1:])) + 1
    return TwinSpeed(
        morphology=name,
        evals_per_s=1.0 / full[best],
        real_time_factor=sim_s / full[best],
        physics_share=share[best],
        raw_steps_per_s=steps / min(raw[1:]),
        loop_steps_per_s=steps / full[best],
    )
