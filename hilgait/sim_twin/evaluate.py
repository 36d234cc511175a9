"""Evaluate genomes on the twin: the fitness function for simulation studies, and the fast "reality" rig.

``TwinEvaluator`` keeps one ``TwinRobot`` (one BulletClient) and rebuilds the
world for every genome, starting at rest in the gait's own start pose, so a
genome's result depends on nothing but the genome, the morphology, the trial
settings and the physics (and, for physics with per-trial variation, the
trial's number): the same on every call, in every process.

``RealityEvaluator`` is the same walk on a "reality" physics (``--reality FILE``:
another servo law, masses, friction, with per-trial variation; or the outside
rig's, ``engine = "mujoco"``, on MuJoCo): the virtual
rig's robot without its pty, bus and wall clock, so a benchmark can walk
hundreds of "rig" trials in minutes. Its trials are numbered in the order they
are walked, so the same genome scores differently each time, and the whole
sequence is the same for a seed.

An ensemble physics (``[[ensemble]]``, docs/twin.md) is walked on every member:
``walk`` gives the combined result (fitness: the file's statistic of the
members' fitnesses; distance, speed, travel and per-period distances: the
members' mean; clamped: the most) and the members' own fitnesses and speeds,
which a session journals in the trial's ``extra``.
"""


from __future__ import annotations

from typing import Any

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.morphology import morphology
from hilgait.sim_twin.physics import TwinPhysics, ensemble_fitness
from hilgait.sim_twin.reality import Reality, SimulatedRobot, build_robot
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult


class TwinEvaluator:
    """Callable ``genome -> TrialResult`` on a private twin of one morphology with ``physics``.

    ``trial``: the trial's number, which a physics with per-trial variation draws from
    (default: the twin's next trial); without variation it changes nothing.
    """

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), gui: bool = False, physics: Reality = TwinPhysics()) -> None:
        self.morphology = morphology(morphology_name)
        self.config = config
        self.physics = physics
        self._gui = gui
        self._twin: SimulatedRobot | None = None
        ensemble = physics.ensemble if isinstance(physics, TwinPhysics) else ()
        self._members = [TwinEvaluator(morphology_name, config, physics=m) for m in ensemble]

    @property
    def twin(self) -> SimulatedRobot:
        """The twin the trials walk on (built on first use): PyBullet's, or the outside rig's MuJoCo for its physics."""
        if self._twin is None:
            self._twin = build_robot(self.morphology, self.physics, gui=self._gui)
        return self._twin

    def __call__(self, genome: object, trial: int | None = None) -> TrialResult:
        return self.walk(genome, trial)[0]

    def walk(self, genome: object, trial: int | None = None) -> tuple[TrialResult, dict[str, Any]]:
        """The trial's result and what to journal beside it: {} for one twin; an ensemble's members' fitnesses and speeds."""
        if not self._members:
            twin = self.twin
            start = joint_trajectory(genome, self.morphology, np.zeros(1), self.config.timing).q[0]
            twin.reset(start, trial)
            with twin:
                return run_trial(twin, twin.odometer, genome, self.config), {}
        results = [m(genome, trial) for m in self._members]
        assert isinstance(self.physics, TwinPhysics)
        return combine(results, self.physics.ensemble_statistic), {
            "ensemble_fitness": [r.fitness for r in results], "ensemble_speed": [r.speed for r in results],
            "ensemble_statistic": self.physics.ensemble_statistic,
        }

    def close(self) -> None:
        for m in self._members:
            m.close()
        if self._twin is not None:
            self._twin.close()
            self._twin = None


def combine(results: list[TrialResult], statistic: str) -> TrialResult:
    """The ensemble's result for one genome: the statistic of the fitnesses, the members' mean of the rest (clamped: the most)."""
    return TrialResult(
        fitness=ensemble_fitness(np.array([r.fitness for r in results]), statistic),
        distance=float(np.mean([r.distance for r in results])),
        speed=float(np.mean([r.speed for r in results])),
        joint_travel=float(np.mean([r.joint_travel for r in results])),
        clamped=max(r.clamped for r in results),
        period_distance=tuple(float(d) for d in np.mean([r.period_distance for r in results], axis=0)),
    )


class RealityEvaluator(TwinEvaluator):
    """A ``TwinEvaluator`` on a reality physics: trial ``first_trial``, ``first_trial + 1``, ... in call order
    (unless a call names its trial), each with its own draw of ground friction, hub friction and servo warmth."""

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), physics: Reality = TwinPhysics(), first_trial: int = 1) -> None:
        super().__init__(morphology_name, config, physics=physics)
        self.next_trial = first_trial

    def __call__(self, genome: object, trial: int | None = None) -> TrialResult:
        k = self.next_trial if trial is None else trial
        self.next_trial = k + 1
        return super().__call__(genome, k)
