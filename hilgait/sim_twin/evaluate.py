"""Evaluate genomes on the twin: the fitness function for simulation studies.

``TwinEvaluator`` keeps one ``TwinRobot`` (one BulletClient) and rebuilds the
world for every genome, starting at rest in the gait's own start pose, so a
genome's result depends on nothing but the genome, the morphology and the
trial settings: the same on every call, in every process.
"""

from __future__ import annotations

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.morphology import morphology
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trials.trial.loop import run_trial
from hilgait.trials.trial.plan import TrialConfig
from hilgait.trials.trial.result import TrialResult


class TwinEvaluator:
    """Callable ``genome -> TrialResult`` on a private twin of one morphology."""

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), gui: bool = False) -> None:
        self.morphology = morphology(morphology_name)
        self.config = config
        self._gui = gui
        self._twin: TwinRobot | None = None

    def __call__(self, genome: object) -> TrialResult:
        if self._twin is None:
            self._twin = TwinRobot(self.morphology, gui=self._gui)
        start = joint_trajectory(genome, self.morphology, np.zeros(1), self.config.timing).q[0]
        self._twin.reset(start)
        with self._twin:
            return run_trial(self._twin, self._twin.odometer, genome, self.config)

    def close(self) -> None:
        if self._twin is not None:
            self._twin.close()
            self._twin = None
