"""One rig as a worker: a Ray actor holding an opened rig, walking the trials a fleet's head hands it.

``RigWorker`` opens its rig once (``onrobot.open_rig``: the robot from its own
config, with its calibration, joint map and ``[safety]`` policy; or a virtual
rig on simulated time, with its own reality file) and walks one trial at a
time through a journal-less ``RigEvaluator``: its thermal rests, start checks
and operator keys are the rig's own; the head journals, and decides when the
rig walks its reference gait (``walk(..., reference=True)``).

Watchdog: the head pings every rig (``state``: its reply is the live view's row) every ``fleet.PING_S`` seconds of wall
time. When no ping has come for ``WATCHDOG_S`` (the head process or the
network gone), a rig mid-trial is sent the operator's ``abort`` (the runner
stops within a control tick and the trial ends limp) and an idle rig turns its
torque off at once: every servo limp within ``WATCHDOG_S`` + one control tick
(+ the bus's torque-off confirmation) of the last ping. The rig stays open,
so a head that comes back (a resumed session) finds it.

The actor is threaded (``max_concurrency``): ``ping`` and ``torque`` answer
while ``walk`` runs. A trial and the watchdog's torque off never share the bus
(one lock).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import queue
import threading
import time
from typing import Any

import numpy as np

from hilgait.robot.errors import SafetyStop, ThermalStop, VoltageStop
from hilgait.robot.safety import check_start
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trials.app.live import KEYS
from hilgait.trials.app.onrobot import RigChoice, open_rig
from hilgait.trials.evaluation.fleet import RigInfo, RigState, Walked
from hilgait.trials.evaluation.robot import RigEvaluator, SessionStopped
from hilgait.trials.evaluation.view import SessionView
from hilgait.trials.session.config import Config
from hilgait.trials.session.settings import SessionSettings

WATCHDOG_S = 3.0  # no heartbeat for this long: the head is gone, every servo limp
NAMESPACE = "hilgait"  # the Ray namespace served rigs live in
ACTOR_PREFIX = "rig:"  # a served rig's actor name (and custom resource): "rig:<name>"


def calibration_digest(text: str | None) -> str | None:
    return hashlib.sha256(text.encode()).hexdigest() if text else None


def at_normal_priority() -> str | None:
    """This thread (a Ray worker's, which runs the actor's calls) back to nice 0 if it runs lower: Ray starts its workers
    at nice 15, where a rig's control loop and safety watch yield to every other process on its computer. None when
    done (or nothing to do); else what to do, when the OS refuses (lowering niceness needs CAP_SYS_NICE or RLIMIT_NICE)."""
    now = os.getpriority(os.PRIO_PROCESS, 0)
    if now <= 0:
        return None
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0)
    except PermissionError:
        return (
            f"warning: this rig's Ray worker runs at nice {now} (Ray's default for workers), so its trials yield to every other "
            "process on this computer; start this node with  RAY_worker_niceness=0 ray start ...  (or raise its RLIMIT_NICE)"
        )
    return None


class RigWorker:
    """An opened rig behind a Ray actor (module docstring); the fleet head's ``FleetEvaluator`` drives it."""

    def __init__(self, name: str, cfg: Config, choice: RigChoice, watchdog_s: float = WATCHDOG_S, echo: bool = False) -> None:
        self.name, self.cfg, self.watchdog_s = name, cfg, watchdog_s
        niceness = at_normal_priority()  # before the rig's threads start: they inherit it
        self._stack = contextlib.ExitStack()
        self.rig = self._stack.enter_context(open_rig(cfg, choice))
        self._echo = echo
        self._news: list[str] = [niceness] if niceness else []  # lines not yet fetched by ``news`` (a served rig's terminal prints them)
        self.commands: queue.Queue[str] = queue.Queue()
        self.evaluator = self._evaluator(cfg.session)
        self.digest = calibration_digest(choice.calibration_text)
        self._lock = threading.Lock()  # the bus: a trial or the watchdog's torque off
        self._walking = False
        self._doing = "idle"  # what ``state`` says it walks: the head's label of the trial, "reference", "idle", "stopped"
        self._stale_abort = False  # the watchdog's abort, not yet taken by a trial: dropped by the next walk
        self._last_ping = time.monotonic()
        self._closed = threading.Event()
        threading.Thread(target=self._watch, name=f"watchdog {name}", daemon=True).start()

    def _evaluator(self, s: SessionSettings) -> RigEvaluator:
        view = SessionView(
            joint_names=self.rig.robot.morphology.joint_names, echo=self._say if self._echo else None,
        )
        return RigEvaluator(
            self.rig.robot, self.rig.odometer, None, s.trial_config(), self.cfg.safety, move_s=s.move_s, reference_every=0, reevaluate_elite=False,
            view=view, commands=self.commands, prepare=self.rig.prepare,
        )

    def _say(self, line: str) -> None:
        self._news.append(f"[{self.name}] {line}")

    def news(self) -> list[str]:
        """The rig's log lines since the last call: its trials, rests, faults and its watchdog's acts."""
        lines, self._news = self._news, []
        return lines

    def use(self, session: SessionSettings) -> None:
        """Walk the trials of ``session`` (its periods, warm-up, tick and move): a served rig joining a head's session."""
        self.ping()
        with self._lock:
            torque = self.evaluator._torque
            self.evaluator = self._evaluator(session)
            self.evaluator._torque = torque  # the same robot: its torque as it is

    def info(self) -> RigInfo:
        self.ping()  # every call from a head is a heartbeat
        return RigInfo(self.name, self.rig.robot.morphology.name, self.digest, self.rig.simulated, self.rig.robot.clock.now())

    def ping(self) -> float:
        """The head's heartbeat; the time since the previous one (s, wall)."""
        now = time.monotonic()
        gap, self._last_ping = now - self._last_ping, now
        return gap

    def state(self) -> RigState:
        """The head's heartbeat (``ping``), answered with what the rig walks now and its latest telemetry (the live view's row)."""
        self.ping()
        view = self.evaluator.view
        doing = self._doing
        if self.evaluator.runner.paused:  # the operator's pause: the rig waits for resume (its view may still say "between trials")
            doing = f"paused ({doing})" if self._walking else "paused"
        elif self._walking and view.status.startswith("resting"):
            doing = f"resting ({doing})"
        temps = view.temperature
        hottest = float(np.nanmax(temps)) if temps is not None and len(temps) and not np.all(np.isnan(temps)) else float("nan")
        return RigState(self.name, doing, hottest, view.voltage, self.rig.robot.clock.now())

    def command(self, key: str) -> None:
        """An operator's key for this rig (``p``/``r``/``s``/``a``, or its action's name): into its commands queue, which its
        running trial and its next trial's start obey as a single rig's session does."""
        action = KEYS.get(key, key)
        if action not in KEYS.values():
            raise ValueError(f"unknown operator key {key!r}: one of {', '.join(KEYS)}")
        self.ping()
        self.commands.put(action)

    def walk(self, genome: list[float], reference: list[float] | None = None, nominal_s: float = 0.0, label: str = "a trial") -> Walked:
        """Walk ``reference`` (the rig's reference gait, when the head says it is due) and then ``genome``.

        On simulated time the rig's clock is advanced to at least ``nominal_s`` after the walk began (a trial that ended
        early, a fault's, holds its rig for the trial's nominal length): the head's deterministic dispatch relies on it
        (``FleetEvaluator``). A rig that cannot go on (``SessionStopped``: a flat battery, a watchdog abort) returns
        the walk invalid with the cause and ``stopped`` set, its torque off.
        """
        clock = self.rig.robot.clock
        self.ping()
        with self._lock:
            self._walking = True
            self.evaluator.runner.aborted = False  # a head that came back after a watchdog abort
            if self._stale_abort:  # the watchdog's abort, not an operator's key: the head is back
                while not self.commands.empty():
                    self.commands.get_nowait()
                self._stale_abort = False
            start = clock.now()
            ref = None
            try:
                if reference is not None:
                    self._doing = "reference"
                    ref = self.evaluator.trial(np.asarray(reference, dtype=float))
                self._doing = label
                outcome = self.evaluator.trial(np.asarray(genome, dtype=float))
            except SessionStopped as exc:
                with contextlib.suppress(Exception):
                    self.evaluator.torque_off()
                said = str(exc).lower()
                guess = Invalid.ABORTED if "aborted" in said else Invalid.VOLTAGE if "volt" in said else Invalid.BUS_LOST
                kind = _KINDS.get(type(exc.__context__), guess)  # an operator's or the watchdog's abort: aborted
                self._walking, self._doing = False, "stopped"
                return Walked(Outcome.failed(kind, f"rig {self.name}: {exc.message}"), ref, start, clock.now(), exc.message)
            finally:
                self._walking = False
            self._doing = "idle"
            if self.rig.simulated and clock.now() < start + nominal_s:
                clock.sleep_until(start + nominal_s)
            return Walked(outcome, ref, start, clock.now())

    def ready(self) -> str | None:
        """Why this rig cannot start a trial now (its start check on fresh telemetry: a flat battery, a servo too hot),
        else None: a stopped rig rejoins a session only once it could walk (``FleetEvaluator``)."""
        self.ping()
        with self._lock:
            try:
                tel = self.evaluator._telemetry()
                if tel is not None:
                    check_start(tel, self.evaluator.policy)
            except (SafetyStop, SessionStopped) as exc:
                return str(exc.message if isinstance(exc, SessionStopped) else exc)
        return None

    def torque(self) -> list[bool]:
        """Each servo's torque enable: the virtual servos' registers (a virtual rig), else what the evaluator last set."""
        handle = self.rig.handle
        if isinstance(handle, SimRig):
            return [bool(t) for t in handle.core.bus.torque()]
        return [self.evaluator._torque] * len(self.rig.robot.morphology.joint_names)

    def release(self) -> None:
        """Torque off, the rig kept open (a served rig, when a session's head leaves it)."""
        with self._lock:
            self.evaluator.torque_off()

    def close(self) -> None:
        """Torque off and close the rig (its bus, sensors, virtual rig)."""
        self._closed.set()
        self._doing = "stopped"
        with self._lock:
            try:
                self.evaluator.close()
            finally:
                self._stack.close()

    def _watch(self) -> None:
        aborted = False
        while not self._closed.wait(0.1):
            if time.monotonic() - self._last_ping <= self.watchdog_s:
                aborted = False
                continue
            if self._walking and not aborted:
                self._say(f"watchdog: no word from the session's head for {self.watchdog_s:g} s: the trial stops, torque off")
                self.commands.put("abort")  # the runner ends the trial limp within a tick
                self._stale_abort = aborted = True
            elif not self._walking and self._lock.acquire(blocking=False):
                try:
                    if self.evaluator._torque:
                        self._say(f"watchdog: no word from the session's head for {self.watchdog_s:g} s: torque off")
                        self.evaluator.torque_off()
                except Exception as exc:  # the bus too: say so, keep watching
                    self._say(f"watchdog: torque off failed ({exc})")
                finally:
                    self._lock.release()


_KINDS: dict[type, Invalid] = {VoltageStop: Invalid.VOLTAGE, ThermalStop: Invalid.OVERHEAT}  # a start check's stop, by its kind


def ray_actor(worker: type = RigWorker, **options: Any) -> Any:
    """The Ray actor class of ``worker``: threaded (``ping`` beside ``walk``), no CPU reserved (a rig is not a core)."""
    import ray

    remote: Any = ray.remote  # ray's stubs do not type an actor's options
    actor = remote(num_cpus=0, max_concurrency=4)(worker)
    return actor.options(**options) if options else actor
