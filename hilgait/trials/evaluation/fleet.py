"""Several rigs, one session: the ``Evaluator`` that hands a batch's slots to the free rigs of a fleet.

Each rig is a Ray actor holding one opened rig (``trials/app/rigworker.py``:
its calibration, joint map, safety policy, thermal rests); this head journals
every walk with the rig's name and calibration digest (``journal.RIG``),
decides when each rig walks its reference gait (every ``reference_every`` of
*its own* trials: the reference watches that rig's drift), re-walks the elite
once per generation on the next free rig, and heartbeats every rig (its
watchdog turns torque off when the head is gone).

Dispatch is ``dispatch.pull``'s (the twin's Ray backend's scheduler): a free
rig takes the next slot, outcomes are yielded in index order. On the wall
clock (real rigs) the rig free longest takes the lowest pending slot. On
simulated time (virtual rigs) the dispatch follows the rigs' simulated clocks,
so the same seed gives the same journal: the next slot goes to the free rig
whose clock is earliest (ties by name), but only once no busy rig could be
free earlier: a busy rig that started a walk at ``t`` is not free before
``t + nominal`` (the trial's nominal length, move + warm-up + scored periods;
the rig pads a walk that ended sooner to it), so a free rig at ``c`` goes when
``(c, name) < (t + nominal, busy name)`` for every busy rig, and otherwise the
head waits for a busy rig's result. Each assignment is then the one an event
simulation of the rigs on their own clocks makes, whatever the host's speed.

Faults: a rig whose actor stops answering (its process or host gone), or
that cannot go on (a flat battery, a watchdog abort), has that walk journaled
invalid with the cause (``bus lost`` / ``voltage``: not the gait's fault, so not
an attempt against the genome); the session loop re-runs the slot, which the
next free rig takes. Before every batch the head looks for rigs that came
back (a served rig by name, ``reconnect``; a stopped rig whose actor still
answers) and lets them rejoin. Every rig gone: ``SessionStopped``.

Batches vs rigs: a batch of ``pop`` slots on ``R`` rigs ends with idle rigs
unless ``pop`` is a multiple of ``R`` (bo's batch of 4 on 3 rigs leaves one
rig idle in its second round). The fleet does not change the optimizer's
batch: ``evolve --rigs`` refuses nothing, and says so when ``pop`` is not a
multiple of the rig count (an asynchronous ask would change what the
optimizers' journals mean).

Re-walks (``walks_in_parallel``): the final re-walk phase hands all its walks
to one ``evaluate`` call, and a free rig takes the pending walk of the genome
it has walked least in the batch, so each candidate's walks spread over the rigs.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.gait.genome import default_genome
from hilgait.morphology import morphology
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trials.evaluation.dispatch import NoWorkers, pull
from hilgait.trials.evaluation.robot import SessionStopped
from hilgait.trials.session.journal import RIG, RIG_CALIBRATION, Journal

PING_S = 0.5  # the heartbeat period (wall s); the rigs' watchdog acts after WATCHDOG_S without one (rigworker)


@dataclass(frozen=True)
class RigInfo:
    """What a head learns of a rig when it joins: its name, robot and calibration digest, and whether it runs on simulated time."""

    name: str
    morphology: str
    calibration: str | None  # sha256 of the rig's calibration file's text; None: uncalibrated (a virtual rig)
    simulated: bool
    clock: float  # the rig's clock now (s): simulated time for a virtual rig, else its wall clock


@dataclass(frozen=True)
class RigState:
    """A rig as its heartbeat reply tells it, for the live view: what it walks now (a trial's label, "reference",
    "resting", "paused", "idle" or "stopped"), its latest telemetry's hottest servo and battery (NaN: none yet), its clock."""

    name: str
    doing: str
    temperature_max: float
    voltage: float
    clock: float


@dataclass(frozen=True)
class Walked:
    """One walk's return: its outcome (and the reference walk before it, if asked), the rig's clock before and after,
    and ``stopped``: why the rig cannot go on (a flat battery, a watchdog abort), else None."""

    outcome: Outcome
    reference: Outcome | None
    start: float
    end: float
    stopped: str | None = None


@dataclass
class FleetRig:
    """One rig as the head sees it: its actor, what it said when it joined, its clock and its reference count."""

    name: str
    actor: Any
    info: RigInfo
    clock: float
    alive: bool = True
    since_reference: int = 0
    started: float = 0.0  # the clock its running walk started at
    walked: dict[tuple[float, ...], int] = field(default_factory=dict)  # genome -> walks in the current batch


def nominal_s(move_s: float, periods: int, warmup_periods: int, gait_period: float) -> float:
    """A trial's nominal length on its rig's clock: the move into the start pose, then the warm-up and scored periods."""
    return move_s + (periods + warmup_periods) * gait_period


class FleetEvaluator:
    """The session's ``Evaluator`` over a fleet of rig actors (module docstring)."""

    walks_in_parallel = True  # the re-walk phase hands it every walk at once

    def __init__(
        self, rigs: Sequence[tuple[str, Any]], journal: Journal, reconnect: Callable[[str], Any | None] | None = None,
        echo: Callable[[str], None] | None = print,
    ) -> None:
        import ray

        self.journal, self.reconnect, self.echo = journal, reconnect, echo
        s = journal.settings
        self.reference = default_genome(morphology(s.morphology))
        self.nominal = nominal_s(s.move_s, s.periods, s.warmup_periods, s.trial_config().timing.period)
        self.generation = len(journal.generations())
        self.rigs: list[FleetRig] = []
        for name, actor in sorted(rigs, key=lambda r: r[0]):
            info = self._join(name, actor, ray)
            self.rigs.append(FleetRig(name, actor, info, info.clock))
        if len({r.info.simulated for r in self.rigs}) > 1:
            raise UserError("the fleet mixes virtual rigs (simulated time) with real ones", "run virtual rigs and robots in separate sessions")
        self.simulated = bool(self.rigs) and self.rigs[0].info.simulated
        self.states: dict[str, RigState] = {}  # each rig's latest heartbeat reply (the live view's rows)
        self._stop = threading.Event()
        self._pinger = threading.Thread(target=self._heartbeat, name="fleet heartbeat", daemon=True)
        self._pinger.start()

    def _join(self, name: str, actor: Any, ray: Any) -> RigInfo:
        try:
            ray.get(actor.use.remote(self.journal.settings))
            info: RigInfo = ray.get(actor.info.remote())
        except ray.exceptions.RayError as exc:
            raise UserError(f"rig {name} did not open: {_first_line(exc)}", "fix its config (hilgait doctor on its port) and start again") from None
        want = self.journal.settings.morphology
        if info.morphology != want:
            raise UserError(f"rig {name} is a {info.morphology} robot, the session is for the {want} robot", "every rig of a session has the same morphology")
        return info

    # -- Evaluator --------------------------------------------------------------
    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for _, outcome in self._walk(genomes):
            yield outcome

    def close(self) -> None:
        """Stop the heartbeat (the rigs' watchdogs stay armed); the fleet's opener closes the rigs, torque off."""
        self._stop.set()

    def on_generation(self, generation: int, optimizer_name: str) -> None:
        """After generation ``generation``: the best genome so far re-walked once on the next free rig (not for the GA, whose
        population re-walks its elite), as a single rig's session does."""
        self.generation = generation + 1
        s = self.journal.settings
        if not s.reevaluate_elite or optimizer_name == "ga" or any(c["generation"] == generation for c in self.journal.checks("elite")):
            return
        best = self.journal.best()
        if best is not None:
            for _, outcome in self._walk([np.array(best["genome"], dtype=float)]):
                self.journal.add_check(generation, "elite", np.array(best["genome"], dtype=float), outcome)

    # -- dispatch -----------------------------------------------------------------
    def _walk(self, genomes: Sequence[np.ndarray]) -> Iterator[tuple[int, Outcome]]:
        import ray

        self._rejoin(ray)
        every = self.journal.settings.reference_every
        live = [r for r in self.rigs if r.alive]
        for r in live:
            r.since_reference, r.walked = self.journal.trials_since("reference", rig=r.name), {}
        keys = [tuple(float(x) for x in g) for g in genomes]
        references: dict[int, tuple[FleetRig, Outcome]] = {}

        def submit(w: int, slot: int) -> Any:
            rig = live[w]
            due = bool(every) and rig.since_reference >= every
            rig.since_reference = 1 if due else rig.since_reference + 1
            rig.walked[keys[slot]] = rig.walked.get(keys[slot], 0) + 1
            rig.started = rig.clock
            ref = [float(x) for x in self.reference] if due else None
            return rig.actor.walk.remote(list(keys[slot]), ref, self.nominal, f"generation {self.generation + 1} slot {slot + 1}")

        def collect(w: int, slot: int, ref: Any) -> tuple[Outcome, bool]:
            rig = live[w]
            try:
                walked: Walked = ray.get(ref)
            except ray.exceptions.RayError as exc:
                rig.alive = False
                self._say(f"rig {rig.name} stopped answering ({_first_line(exc)}): its walk is invalid, the slot goes to the next free rig")
                return self._attributed(rig, Outcome.failed(Invalid.BUS_LOST, f"rig {rig.name} stopped answering")), False
            rig.clock = walked.end
            if walked.reference is not None:
                references[slot] = (rig, walked.reference)
            if walked.stopped is not None:
                rig.alive = False
                self._say(f"rig {rig.name} stopped: {walked.stopped}; the others go on")
            return self._attributed(rig, walked.outcome), walked.stopped is None

        choose = self._choose_simulated(live, keys) if self.simulated else self._choose_wall(live, keys)
        try:
            for slot, outcome in pull(len(genomes), list(range(len(live))), submit, collect, choose):
                if slot in references:  # journaled in slot order, just before the trial it preceded: the same journal every run
                    rig, walked_ref = references.pop(slot)
                    self.journal.add_check(self.generation, "reference", self.reference, self._attributed(rig, walked_ref))
                self._say_walk(slot, outcome)
                yield slot, outcome
        except NoWorkers:
            raise SessionStopped("every rig of the fleet is gone (stopped answering, flat or stopped by its watchdog)") from None

    @staticmethod
    def _spread(rig: FleetRig, pending: list[int], keys: list[tuple[float, ...]]) -> int:
        """The pending slot ``rig`` takes: the genome it has walked least in this batch, then the lowest slot (a generation's
        genomes are distinct: its lowest slot; re-walks: each candidate's walks over the rigs)."""
        return min(pending, key=lambda s: (rig.walked.get(keys[s], 0), s))

    def _choose_wall(self, live: list[FleetRig], keys: list[tuple[float, ...]]) -> Callable[[list[int], list[int], dict[int, int]], tuple[int, int] | None]:
        def choose(free: list[int], pending: list[int], busy: dict[int, int]) -> tuple[int, int] | None:
            return free[0], self._spread(live[free[0]], pending, keys)

        return choose

    def _choose_simulated(
        self, live: list[FleetRig], keys: list[tuple[float, ...]],
    ) -> Callable[[list[int], list[int], dict[int, int]], tuple[int, int] | None]:
        def choose(free: list[int], pending: list[int], busy: dict[int, int]) -> tuple[int, int] | None:
            w = min(free, key=lambda i: (live[i].clock, live[i].name))
            earliest = (live[w].clock, live[w].name)
            if any(earliest > (live[b].started + self.nominal, live[b].name) for b in busy):
                return None  # a busy rig could be free first: wait for it
            return w, self._spread(live[w], pending, keys)

        return choose

    def _attributed(self, rig: FleetRig, outcome: Outcome) -> Outcome:
        return replace(outcome, extra={**(outcome.extra or {}), RIG: rig.name, RIG_CALIBRATION: rig.info.calibration})

    def _rejoin(self, ray: Any) -> None:
        """Rigs that were gone and answer again rejoin, on the clock they report: a served rig found by name (``reconnect``),
        or a rig whose own actor still answers (one that stopped: a flat battery charged, a watchdog abort), once its start
        check passes (``ready``)."""
        for rig in self.rigs:
            if rig.alive:
                continue
            actor = self.reconnect(rig.name) if self.reconnect is not None else rig.actor
            if actor is None:
                continue
            try:
                ray.get(actor.use.remote(self.journal.settings), timeout=30)
                if ray.get(actor.ready.remote(), timeout=60) is not None:  # still flat or hot: it stays out
                    continue
                info: RigInfo = ray.get(actor.info.remote(), timeout=30)  # its clock after the check's bus reads
            except (ray.exceptions.RayError, TimeoutError):
                continue
            rig.actor, rig.info, rig.clock, rig.alive = actor, info, max(rig.clock, info.clock), True
            self._say(f"rig {rig.name} is back and rejoins")

    def clocks(self) -> dict[str, float]:
        """Each rig's clock (s) as the head last heard it: simulated rig time for virtual rigs."""
        return {r.name: r.clock for r in self.rigs}

    def rig_states(self) -> list[RigState]:
        """Every rig's latest heartbeat reply, in the fleet's order (by name: the live view's rows, its keys' numbers); a rig
        not heard yet, or gone, says so."""
        def row(r: FleetRig) -> RigState:
            last = self.states.get(r.name)
            if last is None:
                return RigState(r.name, "starting" if r.alive else "stopped", float("nan"), float("nan"), r.clock)
            return last if r.alive else replace(last, doing="stopped")

        return [row(r) for r in self.rigs]

    def command(self, action: str, rig: int | None = None) -> None:
        """An operator's key (``pause``, ``resume``, ``skip``, ``abort``) for every rig (None) or the ``rig``-th (1-based, by name)."""
        for k, r in enumerate(self.rigs, 1):
            if rig is None or rig == k:
                try:
                    r.actor.command.remote(action)
                except Exception:  # a dead rig's handle: nothing to steer
                    pass

    def _heartbeat(self) -> None:
        """Every rig's ``state`` each ``PING_S``: the call is its heartbeat, its reply the live view's row (a reply not
        back by the next tick is read then; a rig that never answers keeps its last row)."""
        import ray

        pending: dict[str, list[Any]] = {}
        while not self._stop.wait(PING_S):
            for rig in self.rigs:
                if not rig.alive:
                    continue
                refs = pending.setdefault(rig.name, [])
                try:
                    refs.append(rig.actor.state.remote())
                    ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
                    for ref in [r for r in refs if r in ready]:
                        self.states[rig.name] = ray.get(ref)
                    pending[rig.name] = [r for r in refs if r not in ready][-20:]
                except Exception:  # a dead rig: its walk's result says so
                    pending[rig.name] = []

    def _say(self, line: str) -> None:
        if self.echo is not None:
            self.echo(line)

    def _say_walk(self, slot: int, outcome: Outcome) -> None:
        rig = (outcome.extra or {}).get(RIG, "?")
        if outcome.valid and outcome.result is not None:
            r = outcome.result
            self._say(f"generation {self.generation + 1} slot {slot + 1} on rig {rig}: {r.distance:.3f} m at {r.speed:.3f} m/s, fitness {r.fitness:.2f}")
        else:
            self._say(f"generation {self.generation + 1} slot {slot + 1} on rig {rig}: invalid ({outcome.reason}), re-run later")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
