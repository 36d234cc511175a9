"""The twin's predicted speed for every rig trial, computed beside the rig, never in its way.

``SpeedPredictor`` starts one worker process with the session (spawned, at a
lower CPU priority, holding its own twin with the session's twin physics).
The rig evaluator submits each genome as its trial starts and collects the
prediction when the trial ends (a twin trial takes well under a second; a rig
trial ~17 s), so the journal row gets ``extra["predicted_speed"]`` (m/s) at no
cost to the rig's tick. A prediction not ready within ``wait_s`` after the
trial, or one that failed, is left out of the row (``predicted_speed`` absent,
``prediction_error`` says why): the rig never waits on the twin for long.
On simulated time (a dry run in process) ``inline=True`` walks each
prediction in this process when it is submitted (no worker to spawn or wait
for: a twin trial costs a fraction of the simulated trial), so every row has
it whatever the host's load; a genome walked again (an elite, a re-walk) gets
the prediction its first walk got, which is what walking it again gives when
the twin's trials do not vary (``repeatable``: every trial is rebuilt from
scratch, bit for bit). With an ensemble twin (``[[ensemble]]``) each
member predicts: ``predicted_speed`` is the members' mean, ``predicted_speed_std``
their spread and ``predicted_speeds`` the members' own.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import signal
from concurrent.futures import Future

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.morphology import morphology
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.loop import run_trial
from hilgait.trial.plan import TrialConfig

_TWINS: dict[tuple[str, str], TwinRobot] = {}  # per worker process: (morphology, physics as JSON) -> its twin


def twin_speed(morphology_name: str, config: TrialConfig, physics: TwinPhysics, genome: np.ndarray) -> float:
    """The twin's speed (m/s) for ``genome``: a trial from rest in the gait's start pose, as ``TwinEvaluator`` walks it."""
    key = (morphology_name, json.dumps(physics.to_dict(), sort_keys=True, default=str))
    if key not in _TWINS:
        _TWINS[key] = TwinRobot(morphology(morphology_name), physics)
    return walk_speed(_TWINS[key], config, genome)


def twin_speeds(morphology_name: str, config: TrialConfig, physics: TwinPhysics, genome: np.ndarray) -> list[float]:
    """Each member's speed (m/s) for ``genome`` (one twin: a list of one)."""
    return [twin_speed(morphology_name, config, m, genome) for m in physics.members()]


def speed_extra(speeds: list[float]) -> dict[str, float | str | list[float]]:
    """The journal's extra for the members' predicted speeds: the mean, and for an ensemble its spread and the members'."""
    if len(speeds) == 1:
        return {"predicted_speed": float(speeds[0])}
    return {"predicted_speed": float(np.mean(speeds)), "predicted_speed_std": float(np.std(speeds)), "predicted_speeds": [float(v) for v in speeds]}


def walk_speed(twin: TwinRobot, config: TrialConfig, genome: np.ndarray) -> float:
    """``genome``'s speed (m/s) on ``twin``, from rest in the gait's start pose."""
    start = joint_trajectory(genome, twin.morphology, np.zeros(1), config.timing).q[0]
    twin.reset(start)
    with twin:
        return float(run_trial(twin, twin.odometer, genome, config).speed)


def repeatable(physics: TwinPhysics) -> bool:
    """True when every member walks a genome the same in every trial: no per-trial draws (``variation``), no reading noise."""
    def fixed(m: TwinPhysics) -> bool:
        v = m.variation
        return not (v.ground_friction or v.hub_friction or v.servo_warmth or m.noise.position_ticks)

    return all(fixed(m) for m in physics.members())


def _lower_priority() -> None:
    # Ctrl-C reaches the whole foreground process group: the session ends this worker itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(10)  # the rig's processes (bus, camera, runner) come first
    except OSError:
        pass


class SpeedPredictor:
    """``submit(genome)`` returns a future of the twin's speed; ``speed(future)`` its value, or None with the reason."""

    def __init__(
        self, morphology_name: str, config: TrialConfig, physics: TwinPhysics = TwinPhysics(), wait_s: float = 10.0, inline: bool = False,
    ) -> None:
        self.morphology_name, self.config, self.physics, self.wait_s = morphology_name, config, physics, wait_s
        self._twins = [TwinRobot(morphology(morphology_name), m) for m in physics.members()] if inline else []
        self._walked: dict[bytes, list[float]] | None = {} if inline and repeatable(physics) else None  # genome -> speeds
        self._pool = None if inline else concurrent.futures.ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn"), initializer=_lower_priority,
        )

    def submit(self, genome: np.ndarray) -> Future:
        genome = np.asarray(genome, dtype=float)
        if self._pool is not None:
            return self._pool.submit(twin_speeds, self.morphology_name, self.config, self.physics, genome)
        future: Future = Future()
        key = genome.tobytes()
        try:
            speeds = self._walked.get(key) if self._walked is not None else None
            if speeds is None:
                speeds = [walk_speed(t, self.config, genome) for t in self._twins]
                if self._walked is not None:
                    self._walked[key] = speeds
            future.set_result(list(speeds))
        except Exception as exc:  # as a broken worker's: it must not stop the rig session
            future.set_exception(exc)
        return future

    def extra(self, future: Future) -> dict[str, float | str | list[float]]:
        """The journal's extra for a submitted prediction: ``predicted_speed`` (and an ensemble's spread), or ``prediction_error``."""
        try:
            return speed_extra(future.result(timeout=self.wait_s))
        except concurrent.futures.TimeoutError:
            future.cancel()
            return {"prediction_error": f"the twin took more than {self.wait_s:g} s"}
        except Exception as exc:  # a broken worker must not stop the rig session
            return {"prediction_error": f"{type(exc).__name__}: {exc}"}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        for t in self._twins:
            t.close()
        self._twins = []
