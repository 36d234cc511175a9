"""The asynchronous trial runner: one gait on the rig (or the twin) as concurrent asyncio tasks.

A trial is a smooth move into the gait's start pose, an unscored warm-up and
the scored periods. Four tasks share it:

* control: a fixed tick (default 100 Hz) that reads the joints and the hub and
  writes the next targets; blocking bus calls run in a worker thread;
* odometry (20 Hz, real time): the fused hub odometer read between period
  boundaries, feeding the Kalman filter with the encoder's lines and the
  camera thread's frames, and stopping the trial when tracking is lost (the
  control task reads it itself exactly at each period boundary, for scoring);
* telemetry (~1 Hz): the servos' temperatures and voltages for the log and
  the operator view (the driver itself checks every reading against the
  ``SafetyPolicy`` and raises ``ThermalStop``/``VoltageStop``/``LoadStop``);
* supervisor: operator commands from a thread-safe ``queue.Queue``: ``pause`` and
  ``skip`` stop the trial (invalid, re-run later; after a pause the session
  waits for ``resume``), ``abort`` stops it and ends the session.

Whatever stops a trial early (heat, a servo fault, the bus, lost tracking, the
operator) becomes an invalid ``Outcome`` that says why; the exception never
escapes the runner, and the caller's ``with robot:`` turns torque off. The
same code runs on the twin: its clock advances physics instead of sleeping,
so a trial takes a fraction of a second.
"""

from __future__ import annotations

import asyncio
import math
import queue
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hilgait.clock import Clock, WallClock
from hilgait.gait.controller import joint_trajectory
from hilgait.robot.encoder import StaleOdometry
from hilgait.robot.errors import BusError, LoadStop, RobotError, ServoFault, ThermalStop, VoltageStop
from hilgait.robot.interface import HubReading, Odometer, Robot, Telemetered
from hilgait.robot.safety import Telemetry
from hilgait.trial.log import TickRecorder, TrialRecord, recorder_for, trial_header
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.plan import TrialConfig
from hilgait.trial.result import TrialResult, at_ticks, result_from_ticks

MAX_OVERRUN = 0.2  # a trial whose scored part runs > 20% longer than planned (late ticks) is invalid


class TrialStopped(Exception):
    """Ends a trial early, of ``kind``; the detail goes into the journal."""

    def __init__(self, kind: Invalid, detail: str) -> None:
        super().__init__(detail)
        self.kind, self.detail = kind, detail


class TrackingLost(RobotError):
    """The hub position is unknown: its uncertainty grew past the limit, or the sensor failed."""


@dataclass
class TrialLog:
    """What the runner measured besides the score: shown live and journaled."""

    lateness: list[float] = field(default_factory=list)  # s, each control tick's start minus its schedule
    peak_temperature: float = math.nan  # deg C, hottest servo seen during the trial
    min_voltage: float = math.nan  # V
    distance_sigma: float = math.nan  # m, 1-sigma of the scored distance
    live_distance: float = 0.0  # m, arc since the scored part began (for the operator view)
    live_speed: float = 0.0  # m/s, over the last period
    phase: str = "idle"  # move, warmup, scored, done
    record: TrialRecord | None = None  # the per-tick log (``hilgait.trial.log``), a stopped trial's as far as it got
    position_reads: list[int] = field(default_factory=list)  # per servo, position reads over the warm-up and scored ticks
    read_span_s: float = math.nan  # s, the time those reads span

    def read_hz(self) -> list[float]:
        """Each servo's achieved position read rate (Hz): on a slow bus the driver reads them round robin."""
        return [c / self.read_span_s if self.read_span_s > 0 else math.nan for c in self.position_reads]

    def summary(self) -> dict[str, Any]:
        late = np.abs(np.asarray(self.lateness)) if self.lateness else np.zeros(1)
        return {
            "tick_lateness_p50_ms": float(np.percentile(late, 50) * 1e3),
            "tick_lateness_p99_ms": float(np.percentile(late, 99) * 1e3),
            "position_read_hz": [round(f, 1) for f in self.read_hz()],
            "peak_temperature_c": self.peak_temperature,
            "min_voltage_v": self.min_voltage,
            "distance_sigma_m": self.distance_sigma,
        }


class AsyncClock:
    """The runner's view of a ``Clock``: wall time sleeps on the event loop, simulated time advances physics.

    Only the control task calls ``advance_until``; other tasks ``sleep_until``,
    which in simulated time waits for the control task to get there.
    """

    def __init__(self, clock: Clock, realtime: bool) -> None:
        self._clock = clock
        self.realtime = realtime
        self._moved = asyncio.Event()

    def now(self) -> float:
        return self._clock.now()

    async def advance_until(self, t: float) -> None:
        if self.realtime:
            # The event loop wakes ~1 ms late; sleep to 1 ms before and spin the rest.
            remaining = t - self._clock.now()
            if remaining > 0.001:
                await asyncio.sleep(remaining - 0.001)
            self._clock.sleep_until(t)
        else:
            self._clock.sleep_until(t)
            self._moved.set()
            self._moved.clear()
            await asyncio.sleep(0)

    async def sleep_until(self, t: float) -> None:
        if self.realtime:
            await asyncio.sleep(max(0.0, t - self._clock.now()))
            return
        while self._clock.now() < t:
            await self._moved.wait()

    async def io(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a blocking call: in a worker thread in real time, inline in simulated time."""
        if self.realtime:
            return await asyncio.to_thread(fn, *args)
        return fn(*args)


def smooth_move(q_from: np.ndarray, q_to: np.ndarray, n: int) -> np.ndarray:
    """n + 1 poses from q_from to q_to on a cosine ramp (zero speed at both ends).

    q(s) = q_from + (q_to - q_from) (1 - cos(pi s)) / 2,  s = 0 .. 1
    """
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    return q_from + (q_to - q_from) * (1.0 - np.cos(np.pi * s)) / 2.0


_KINDS: tuple[tuple[type[BaseException], Invalid], ...] = (
    (ThermalStop, Invalid.OVERHEAT), (VoltageStop, Invalid.VOLTAGE), (LoadStop, Invalid.OVERLOAD),
    (ServoFault, Invalid.SERVO_FAULT), (BusError, Invalid.BUS_LOST), (TrackingLost, Invalid.TRACKING_LOST),
)


def failed_outcome(exc: BaseException) -> Outcome:
    """The invalid outcome, typed by what stopped the trial (the exception's text is the detail)."""
    if isinstance(exc, TrialStopped):
        return Outcome.failed(exc.kind, exc.detail)
    for cls, kind in _KINDS:
        if isinstance(exc, cls):
            return Outcome.failed(kind, str(exc))
    return Outcome.failed(Invalid.ERROR, f"{type(exc).__name__}: {exc}")


class TrialRunner:
    """Runs trials on one entered ``Robot`` with its ``Odometer``; never raises for a failed trial."""

    def __init__(
        self,
        robot: Robot,
        odometer: Odometer,
        config: TrialConfig = TrialConfig(),
        realtime: bool | None = None,
        move_s: float = 1.5,
        telemetry_hz: float = 1.0,
        odometry_hz: float = 20.0,
        max_sigma_m: float = 0.05,
        commands: queue.Queue[str] | None = None,
        record: bool = True,
    ) -> None:
        self.robot = robot
        self.odometer = odometer
        self.config = config
        self._realtime = realtime
        self.move_s = move_s
        self.telemetry_hz = telemetry_hz
        self.odometry_hz = odometry_hz
        self._latest: HubReading | None = None
        self.max_sigma_m = max_sigma_m
        self.commands = commands
        self.record = record  # keep each trial's per-tick log in ``TrialLog.record``
        self._recorder: TickRecorder | None = None
        self.log = TrialLog()
        self.last_telemetry: Telemetry | None = None
        self.paused = False  # set by a "pause" command; the session clears it on "resume"
        self.aborted = False  # set by an "abort" command; the session ends

    def _telemetry_fn(self) -> Callable[[], Telemetry] | None:
        # The latest round-robin readings, without bus traffic of its own (the control task owns the bus).
        return self.robot.latest_telemetry if isinstance(self.robot, Telemetered) else None

    async def run(self, genome: np.ndarray) -> tuple[Outcome, TrialLog]:
        """One trial; the outcome is invalid with a reason when anything stopped it."""
        self.log = TrialLog()
        genome = np.asarray(genome, dtype=float)
        self._recorder = recorder_for(self.robot.morphology.name, self.config) if self.record else None
        realtime = self._realtime if self._realtime is not None else isinstance(self.robot.clock, WallClock)
        clock = AsyncClock(self.robot.clock, realtime)
        done = asyncio.Event()
        control = asyncio.ensure_future(self._control(clock, genome))
        self._latest = None
        helpers = [asyncio.ensure_future(self._telemetry(clock, done)), asyncio.ensure_future(self._odometry(clock, done))]
        if self.commands is not None:
            helpers.append(asyncio.ensure_future(self._supervise(done)))
        try:
            pending = {control, *helpers}
            while not control.done():
                finished, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                for task in finished:
                    if task.exception() is not None:
                        raise task.exception()  # type: ignore[misc]
            self.log.phase = "done"
            outcome = Outcome(control.result())
        except (RobotError, TrialStopped, OSError) as exc:
            self.log.phase = "stopped"
            outcome = failed_outcome(exc)
        finally:
            done.set()
            for task in [control, *helpers]:
                task.cancel()
            await asyncio.gather(control, *helpers, return_exceptions=True)
        if self._recorder is not None:
            header = trial_header(self.robot.morphology.name, self.config, genome)
            self.log.record = self._recorder.record({**header, "valid": outcome.valid, "reason": outcome.reason})
        return outcome, self.log

    async def _control(self, clock: AsyncClock, genome: np.ndarray) -> TrialResult:
        cfg, robot, log = self.config, self.robot, self.log
        n = cfg.ticks_per_period
        total = (cfg.warmup_periods + cfg.periods) * n
        times = np.arange(total + 1) / cfg.tick_hz
        traj = joint_trajectory(genome, robot.morphology, times, cfg.timing)
        scored = joint_trajectory(genome, robot.morphology, times[cfg.warmup_periods * n : -1], cfg.timing)
        dt = 1.0 / cfg.tick_hz

        # 1. Smooth move from wherever the joints are into the gait's start pose.
        await self._move_to(clock, traj.q[0])

        # 2. Warm-up and scored periods, measuring every tick.
        positions = np.empty((total + 1, traj.q.shape[1]))
        read_t = np.empty_like(positions)  # s, when each position was read (NaN position: not read in that tick)
        arc = np.empty(total + 1)
        pitch = np.empty(total + 1)
        sigma = np.empty(total + 1)
        first = cfg.warmup_periods * n
        rec = self._recorder
        telemetered = isinstance(robot, Telemetered)
        seen = np.full(traj.q.shape[1], np.nan)  # when each servo's telemetry load was last read
        t0 = clock.now()
        t_first = t0
        if rec is not None:
            rec.start(t0)
        for k in range(total + 1):
            now = clock.now()
            if k == first:
                t_first = now
            log.lateness.append(now - (t0 + times[k]))
            state = await clock.io(robot.read)
            positions[k] = state.position
            read_t[k] = state.t if state.read_t is None else state.read_t
            if rec is not None:
                rec.read(k, now, state.position, state.t if state.read_t is None else state.read_t, state.effort)
                if telemetered:
                    seen = self._record_loads(rec, k, seen)
            # Scoring needs the hub exactly at period boundaries; in real time the odometry task
            # keeps the filter fed (and watches for lost tracking) between them.
            boundary = k == 0 or (k >= first and (k - first) % n == 0)
            hub = self._hub() if boundary or not clock.realtime or self._latest is None else self._latest
            arc[k], pitch[k], sigma[k] = hub.arc, hub.pitch, hub.sigma
            if rec is not None:
                rec.hub(k, hub.t, hub.arc, hub.sigma, hub.pitch)
            log.phase = "warmup" if k < first else "scored"
            if k >= first:
                log.live_distance = arc[k] - arc[first]
                back = max(first, k - n)
                log.live_speed = (arc[k] - arc[back]) / max((k - back) * dt, dt)
            if k < total:
                if rec is not None:
                    rec.wrote(k, clock.now(), traj.q[k + 1])
                await clock.io(robot.write, traj.q[k + 1])
                await clock.advance_until(t0 + times[k + 1])
        log.distance_sigma = float(math.hypot(sigma[first], sigma[-1]))
        # A late tick delays every later one (the gait runs slower, it never skips): fitness is per
        # gait period and unaffected, but a badly dilated trial is a different, slower gait.
        # Reading fewer positions (a slow bus, round robin) is fine: they are interpolated at the ticks' times.
        took = clock.now() - t_first
        log.position_reads = [int(c) for c in np.isfinite(positions).sum(axis=0)]
        log.read_span_s = float(clock.now() - t0)
        self._check_timing(took)
        return result_from_ticks(cfg, at_ticks(positions, read_t, t0 + times), arc, pitch, scored.clamped)

    async def _move_to(self, clock: AsyncClock, start: np.ndarray) -> None:
        """The smooth move (``move_s`` long, one write a tick) from wherever the joints are to the gait's ``start`` pose."""
        robot, dt = self.robot, 1.0 / self.config.tick_hz
        self.log.phase = "move"
        here = np.full(start.shape[0], np.nan)
        for _ in range(4 * len(here)):  # a driver on a slow bus reads the joints round robin: until every one is known
            q = (await clock.io(robot.read)).position
            here = np.where(np.isfinite(q), q, here)
            if np.isfinite(here).all():
                break
        moves = smooth_move(here, start, max(1, round(self.move_s * self.config.tick_hz)))
        t0 = clock.now()
        for k, q in enumerate(moves[1:]):
            await clock.io(robot.write, q)
            await clock.advance_until(t0 + (k + 1) * dt)

    def _check_timing(self, took: float) -> None:
        """Refuse a trial whose scored periods took ``took`` s, more than ``MAX_OVERRUN`` over the plan: a badly dilated
        trial is a different, slower gait (``Invalid.OVERRUN``)."""
        planned = self.config.periods * self.config.timing.period
        if took > (1.0 + MAX_OVERRUN) * planned:
            late = np.abs(np.asarray(self.log.lateness)) * 1e3
            raise TrialStopped(
                Invalid.OVERRUN,
                f"the gait's timing slipped: {planned:.1f} s of scored walking took {took:.1f} s "
                f"(tick lateness p50 {np.percentile(late, 50):.0f} ms, p99 {np.percentile(late, 99):.0f} ms): the host or the bus is too slow; "
                "close other programs, and run `hilgait doctor` to measure the bus"
            )

    def _record_loads(self, rec: TickRecorder, k: int, seen: np.ndarray) -> np.ndarray:
        """The loads the driver's telemetry round robin read since the last tick (no bus traffic), into tick ``k``."""
        tel = self.robot.latest_telemetry()  # type: ignore[attr-defined]  # Telemetered, checked by the caller
        sampled = getattr(tel, "sampled_t", None)
        if sampled is None:
            return seen
        sampled = np.asarray(sampled, dtype=float)
        new = np.isfinite(sampled) & ~(sampled <= seen)
        if new.any():
            rec.loads(k, np.where(new, np.asarray(tel.load_nm, dtype=float), np.nan))
        return np.where(np.isfinite(sampled), sampled, seen)

    def _hub(self) -> HubReading:
        try:
            hub = self.odometer.read()
        except StaleOdometry as exc:
            raise TrackingLost(str(exc)) from None
        if not math.isfinite(hub.arc) or hub.sigma > self.max_sigma_m:
            raise TrackingLost(
                f"hub position uncertain ({hub.sigma * 100:.1f} cm 1-sigma > {self.max_sigma_m * 100:.1f} cm): "
                "check the encoder and the camera's view of the marker"
            )
        self._latest = hub
        return hub

    async def _odometry(self, clock: AsyncClock, done: asyncio.Event) -> None:
        """Real time: read the fused odometer at ``odometry_hz`` (encoder lines and camera frames into the filter)."""
        if not clock.realtime:
            return  # simulated time: the control task reads the odometer every tick
        while not done.is_set():
            if self.log.phase == "move":
                try:  # feed the filter while the legs move into pose; it may still be waking up
                    self._hub()
                except TrackingLost:
                    pass
            else:
                self._hub()
            await asyncio.sleep(1.0 / self.odometry_hz)

    async def _telemetry(self, clock: AsyncClock, done: asyncio.Event) -> None:
        fn = self._telemetry_fn()
        if fn is None or self.telemetry_hz <= 0:
            return
        period = 1.0 / self.telemetry_hz
        next_t = clock.now()
        while not done.is_set():
            tel: Telemetry = fn()
            self.last_telemetry = tel
            if self._recorder is not None:
                self._recorder.telemetry(clock.now(), tel.temperature_c, tel.voltage_v)
            if np.isfinite(tel.temperature_c).any():
                self.log.peak_temperature = float(np.nanmax([self.log.peak_temperature, *tel.temperature_c]))
                self.log.min_voltage = float(np.nanmin([self.log.min_voltage, *tel.voltage_v]))
            next_t += period
            await clock.sleep_until(next_t)

    async def _supervise(self, done: asyncio.Event) -> None:
        assert self.commands is not None
        while not done.is_set():
            try:
                command = self.commands.get_nowait()
            except queue.Empty:
                await asyncio.sleep(0.05)
                continue
            if command == "pause":
                # Walking on after a pause would spoil the timing and the distance: stop, re-run later.
                self.paused = True
                raise TrialStopped(Invalid.PAUSED, "by the operator")
            if command == "skip":
                raise TrialStopped(Invalid.SKIPPED, "by the operator")
            if command == "abort":
                self.aborted = True
                raise TrialStopped(Invalid.ABORTED, "by the operator")
