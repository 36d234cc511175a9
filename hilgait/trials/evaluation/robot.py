"""On-robot sessions: the evolution loop's trials walked one by one on a ``Robot`` in real time.

``RigEvaluator`` is the session's ``Evaluator`` for the rig (and for the twin
through the same runner). Around every trial it:

* handles the operator: ``pause`` waits (torque off) for ``resume``, ``abort``
  ends the session with everything journaled;
* rests the servos, torque off, when one is warmer than the policy's
  ``warm_c`` until all are at ``cool_c``, and refuses to start outside the
  start window (heat, battery);
* walks the reference gait every ``reference_every`` trials and, once per
  generation, the best genome so far (for optimizers whose population does not
  already re-walk it), journaled as checks, to see drift from the battery,
  wear and heat (bo is told them at its next tell: ``loop.observe_checks``);
* hands the journal the trial's per-tick log (``Outcome.log``, saved as a
  sidecar file) and, given a ``SpeedPredictor``, the twin's predicted speed for
  the genome (``extra["predicted_speed"]``), computed in its worker process
  while the rig walks.

Torque stays on from one trial to the next, so the robot does not drop onto
its support and stand up again for every trial (and the stall watch does not
mistake standing up for a blocked joint); it goes off for rests and pauses,
after a trial stopped by the robot (heat, a fault, the bus), and on every way
out of the session (``close``, which ``run_rig_session`` always calls).
"""

from __future__ import annotations

import asyncio
import queue
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from typing import Protocol

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome
from hilgait.robot.errors import RobotError, SafetyStop
from hilgait.robot.interface import Odometer, Robot, Telemetered, Torque
from hilgait.robot.safety import SafetyPolicy, Telemetry, check_start, cool_enough, needs_rest
from hilgait.trial.outcome import Outcome
from hilgait.trial.plan import TrialConfig
from hilgait.trial.runner import TrialLog, TrialRunner, failed_outcome
from hilgait.trials.evaluation.predict import SpeedPredictor
from hilgait.trials.evaluation.view import SessionView
from hilgait.trials.session.journal import Journal


class SessionStopped(UserError):
    """The session cannot go on (operator abort, flat battery, bus gone); the journal is consistent: --resume."""


class RigRobot(Robot, Torque, Protocol):
    """What the rig evaluator drives: a ``Robot`` whose torque it switches between trials."""


CHECKS = ("elite", "reference")  # the walks outside the population that the view names by kind


class RigEvaluator:
    """Trials one at a time through the asyncio ``TrialRunner``; implements the session's ``Evaluator``.

    Without a ``journal`` it walks single trials only (``trial``): a fleet's rig, whose head journals and decides the checks.
    """

    def __init__(
        self,
        robot: RigRobot,
        odometer: Odometer,
        journal: Journal | None,
        config: TrialConfig = TrialConfig(),
        policy: SafetyPolicy = SafetyPolicy(),
        move_s: float = 1.5,
        reference_every: int = 10,
        reevaluate_elite: bool = True,
        view: SessionView | None = None,
        commands: queue.Queue[str] | None = None,
        rest_poll_s: float = 5.0,
        bus_wait_s: float = 10.0,
        prepare: Callable[[np.ndarray], None] | None = None,
        predictor: SpeedPredictor | None = None,
    ) -> None:
        self.robot, self.journal, self.policy = robot, journal, policy
        self.commands = commands if commands is not None else queue.Queue()
        self.runner = TrialRunner(robot, odometer, config, move_s=move_s, commands=self.commands)
        self.reference = default_genome(robot.morphology)
        self.reference_every = reference_every
        self.reevaluate_elite = reevaluate_elite
        self.view = view or SessionView(joint_names=robot.morphology.joint_names)
        self._plan: object = None  # the bus plan last shown
        self.rest_poll_s, self.bus_wait_s = rest_poll_s, bus_wait_s
        self.clock = robot.clock  # rests and bus waits on the robot's clock: the wall on the rig, simulated time in a dry run in process
        self.generation = 0
        self.prepare = prepare
        self.predictor = predictor
        self._timing = config.timing
        self._torque = False

    # -- Evaluator --------------------------------------------------------------
    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for k, genome in enumerate(genomes):
            if self.reference_every and self._journal().trials_since("reference") >= self.reference_every:
                self.check("reference", self.reference)
            self.view.slot = self._label(k, len(genomes))
            yield self.trial(genome)

    def _label(self, k: int, n: int) -> str:
        """What the view calls the next walk: 'k/n' of a generation, or 're-walk j/J' once the optimizer has stopped."""
        if not (self.view.generations and self.generation >= self.view.generations):
            return f"{k + 1}/{n}"
        s = self._journal().settings
        total, done = s.rewalk * s.rewalk_top, sum(1 for c in self._journal().checks("rewalk") if c["valid"])
        self.view.remaining_trials = max(0, total - done)
        return f"re-walk {done + 1}/{max(total, done + 1)}"

    def close(self) -> None:
        """Torque off (the caller owns the robot and the odometer and closes them); stop the predictor."""
        try:
            self.torque_off()
        finally:
            if self.predictor is not None:
                self.predictor.close()

    def torque_on(self) -> None:
        if not self._torque:
            self.robot.torque_on()  # the driver cleans up after itself when this raises (a bus too slow for the tick: BusTooSlow)
            self._torque = True
            plan = getattr(self.robot, "plan", None)  # a bus driver measures its bus on torque on and plans each tick's reads
            if plan is not None and plan != self._plan:
                self._plan = plan
                self.view.event(f"bus: {plan.describe()}")

    def torque_off(self) -> None:
        """Every servo limp; raises (the driver's ``BusError``) if that could not be confirmed."""
        if self._torque:
            self._torque = False
            self.robot.torque_off()

    def on_generation(self, generation: int, optimizer_name: str) -> None:
        """After generation ``generation``: re-walk the best genome so far, unless the optimizer already does."""
        self.generation = generation + 1
        if not self.reevaluate_elite or optimizer_name == "ga":  # the paper's GA re-walks its elite every generation
            return
        if any(c["generation"] == generation for c in self._journal().checks("elite")):
            return  # already done before an interruption
        best = self._journal().best()
        if best is not None:
            self.check("elite", np.array(best["genome"]), generation)

    # -- trials -------------------------------------------------------------------
    def check(self, kind: str, genome: np.ndarray, generation: int | None = None) -> Outcome:
        """Walk a genome outside the population and journal it as a check."""
        slot = self.view.slot
        self.view.slot = kind
        outcome = self.trial(genome)
        self.view.slot = slot
        self._journal().add_check(self.generation if generation is None else generation, kind, genome, outcome)
        return outcome

    def _journal(self) -> Journal:
        if self.journal is None:
            raise RuntimeError("this RigEvaluator walks single trials (a fleet's rig): its head journals the session")
        return self.journal

    def trial(self, genome: np.ndarray) -> Outcome:
        """One trial, after the operator's commands and a thermal rest; torque stays on unless the robot stopped it."""
        self._between_trials()
        predicted = self.predictor.submit(genome) if self.predictor is not None else None
        if self.prepare is not None:
            self.prepare(joint_trajectory(genome, self.robot.morphology, np.zeros(1), self._timing).q[0])
        view = self.view
        view.status = "moving into the start pose"
        start = time.monotonic()
        try:
            self.torque_on()
        except RobotError as exc:  # would not start (bus silent, a servo fault, too hot): re-run later
            outcome, log = failed_outcome(exc), TrialLog()
        else:
            try:
                done: list[tuple[Outcome, TrialLog]] = []
                asyncio.run(self._run_with_view(genome, done))
                outcome, log = done[0]
            except BaseException:  # Ctrl-C, SIGTERM (SystemExit), a bug: limp first, then let it go
                self._torque_off_or_stop()
                raise
            if outcome.invalid is not None and outcome.invalid.limp_after:
                self._torque_off_or_stop()  # the robot stopped the trial: re-verify it before the next one
        view.trial_seconds.append(time.monotonic() - start)
        view.trial += 1
        where = f"generation {self.generation + 1} trial {view.slot}" if view.slot[:1].isdigit() else f"{view.slot} walk" if view.slot in CHECKS else view.slot
        if outcome.valid and outcome.result is not None:
            r = outcome.result
            view.remaining_trials = max(0, view.remaining_trials - 1) if view.slot[:1].isdigit() else view.remaining_trials
            view.best_speed = float(np.nanmax([view.best_speed, r.speed]))
            view.best_fitness = float(np.nanmax([view.best_fitness, r.fitness]))
            view.event(f"{where}: {r.distance:.3f} m at {r.speed:.3f} m/s, fitness {r.fitness:.2f}")
        else:
            view.faults.append(f"{where}: {outcome.reason}")
            view.event(f"{where}: invalid ({outcome.reason}), re-run later")
        view.status = "between trials"
        if self.runner.aborted:
            raise SessionStopped("aborted by the operator")
        extra = log.summary()
        if predicted is not None and self.predictor is not None:
            extra.update(self.predictor.extra(predicted))
        return replace(outcome, extra=extra, log=log.record)

    def _torque_off_or_stop(self) -> None:
        try:
            self.torque_off()
        except RobotError as exc:
            raise SessionStopped(f"{exc}; the journal is consistent, --resume when the robot is safe") from None

    async def _run_with_view(self, genome: np.ndarray, done: list[tuple[Outcome, TrialLog]]) -> None:
        """The trial, with a small task copying live numbers into the view four times a second (the live view's refresh: a
        trial on simulated time may last a fraction of a second of wall time); its outcome and log go into
        ``done``, not out as the task's result: as ``asyncio.run`` ends it looks up the SIGINT handler it set
        (``signal.getsignal``), whose failed enum lookup formats that handler's repr, a partial holding the main task
        and so the task's result, the whole trial log (2-5 % of a dry run's CPU)."""
        runner, view = self.runner, self.view

        def copy() -> None:
            view.phase = runner.log.phase
            if runner.paused:
                view.status = "paused: the trial stops; press r to resume"
            elif runner.log.phase in ("warmup", "scored"):
                view.status = "walking"
            view.live_distance, view.live_speed = runner.log.live_distance, runner.log.live_speed
            tel = runner.last_telemetry
            if tel is not None:
                view.temperature, view.voltage = tel.temperature_c, float(np.nanmin(tel.voltage_v))

        async def mirror() -> None:
            while True:
                copy()
                await asyncio.sleep(0.25)

        task = asyncio.ensure_future(mirror())
        try:
            done.append(await runner.run(genome))
        finally:
            task.cancel()
            copy()  # the trial's last telemetry, however few times the mirror ran (a short trial on a busy host: none)

    # -- between trials -------------------------------------------------------------
    def _between_trials(self) -> None:
        self._obey_operator()
        tel = self._telemetry()
        if tel is None:
            return
        if needs_rest(tel, self.policy):
            self._torque_off_or_stop()
            tel = self._rest(tel)
        try:
            check_start(tel, self.policy)
        except SafetyStop as exc:
            raise SessionStopped(f"{exc}; then continue with --resume") from None

    def _obey_operator(self) -> None:
        paused = self.runner.paused
        while True:
            try:
                command = self.commands.get(timeout=0.2) if paused else self.commands.get_nowait()
            except queue.Empty:
                if not paused:
                    return
                continue
            if command == "abort":
                raise SessionStopped("aborted by the operator")
            paused = command == "pause" or (paused and command != "resume")
            if paused:
                self._torque_off_or_stop()
            self.view.status = "paused: press r to resume" if paused else "resuming"
            self.view.event("paused by the operator (torque off): press r to resume" if paused else "resumed by the operator")
            self.runner.paused = paused

    def _sleep(self, seconds: float) -> None:
        self.clock.sleep_until(self.clock.now() + seconds)

    def _telemetry(self) -> Telemetry | None:
        if not isinstance(self.robot, Telemetered):
            return None
        read = self.robot.telemetry
        deadline = self.clock.now() + self.bus_wait_s
        while True:
            try:
                return read()
            except RobotError as exc:  # the bus, or a servo fault other than heat and voltage
                if self.clock.now() > deadline:
                    raise SessionStopped(f"bus lost for {self.bus_wait_s:.0f} s ({exc}); check the cable and power, then --resume") from None
                self.view.faults.append(f"between trials: {exc}")
                self._sleep(0.5)

    def _rest(self, tel: Telemetry) -> Telemetry:
        hot = int(np.argmax(tel.temperature_c))
        self.view.event(
            f"resting (torque off): servo {tel.ids[hot]} at {tel.temperature_c[hot]:.0f} C, waiting until every servo is at {self.policy.cool_c:.0f} C"
        )
        while not cool_enough(tel, self.policy):
            hot = int(np.argmax(tel.temperature_c))
            self.view.status = f"resting: servo {tel.ids[hot]} at {tel.temperature_c[hot]:.0f} C, waiting for {self.policy.cool_c:.0f} C"
            self.view.temperature = tel.temperature_c
            self._sleep(self.rest_poll_s)
            self._obey_operator()
            tel = self._telemetry() or tel
        self.view.event(f"rested: hottest servo {float(np.max(tel.temperature_c)):.0f} C")
        return tel
