"""Replay a trial log on the twin, and the loss of one replay; a process pool that replays (physics, log) pairs.

Replay (``replay``): the twin is rebuilt at rest in the trial's logged start
pose (``TwinRobot.reset(q0)``), then each tick's logged goal is commanded at its
logged time on the twin's clock; the twin's joints are taken at every tick and
interpolated to each logged read time, its hub arc at the scored periods'
boundaries.

Loss of one trial (``trial_loss``), replaying the warm-up and the first
``periods`` scored periods (all of them in validation)::

    L = w_q (rms_q / 2 deg)^2 + w_d (rms_d / 1 cm)^2 [+ w_l (rms_l / 0.2 N m)^2 on a bench log]

``rms_q``: the RMS over joints and logged reads of twin minus logged position
(rad; missing reads left out); ``rms_d``: the RMS over the replayed periods of
twin minus logged hub distance per period (m). 2 degrees is ~7 servo ticks, a
tracking error the eye sees; 1 cm a period is a speed error of 0.01 m/s at
the default 1 s period, a tenth of a slow gait's speed. ``w_q = w_d = 1``
(``weights``). The fit minimizes the mean over training trials.

A bench log (``trial.bench``: the robot lifted, the hub locked, one
joint stepped or chirped under a torque limit and a speed cap) is replayed on
a lifted twin under the same limits, and its loss adds the servos' load
register where it was logged: ``rms_l`` the RMS over the logged loads of the
load the twin reports (``read().effort``: the ``ax18`` law's drive torque, the
duty the AX-18's load register reads) minus the logged load (N m), weight
``LOAD_WEIGHT``, scale 0.2 N m (~11 % of the AX-18's stall torque: the register
is the drive's duty, a coarse estimate of torque, not a torque sensor).
Walking logs keep the loss above.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilgait.morphology import Morphology, morphology
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.twin import TwinRobot
from hilgait.trial.log import TrialRecord

SIGMA_Q_RAD = math.radians(2.0)  # loss scale of the joint-tracking RMS
SIGMA_D_M = 0.01  # loss scale of the per-period distance RMS
SIGMA_L_NM = 0.2  # loss scale of a bench log's load RMS
LOAD_WEIGHT = 1.0  # w_l
TIME_SLACK_S = 1e-5  # float32 times (~2 us off at 15 s) must not push a tick on the physics grid one step late


def make_twin(morph: Morphology, physics: TwinPhysics = TwinPhysics(), lifted: bool = False) -> TwinRobot:
    """A twin of ``morph`` with ``physics`` (``lifted``: in the bench's world)."""
    return TwinRobot(morph, physics=physics, lifted=lifted)


def is_bench_log(rec: TrialRecord) -> bool:
    """A servo bench log (its header's ``bench`` table): replayed lifted, under its limits, its loads in the loss."""
    return isinstance(rec.header.get("bench"), dict)


@dataclass(frozen=True)
class Replay:
    """The twin's run of one log's goals: tracking and distance against the log."""

    q_sq: float  # sum of squared position errors (rad^2) over the finite logged reads
    q_n: int  # how many reads
    period_distance: np.ndarray  # m, the twin's hub distance per replayed scored period
    logged_distance: np.ndarray  # m, the log's
    load_sq: float = 0.0  # a bench log's: sum of squared load errors (N m^2) over the logged loads
    load_n: int = 0

    @property
    def load_rms(self) -> float:
        return math.sqrt(self.load_sq / self.load_n) if self.load_n else math.nan

    @property
    def q_rms(self) -> float:
        return math.sqrt(self.q_sq / self.q_n) if self.q_n else math.nan

    @property
    def d_rms(self) -> float:
        e = self.period_distance - self.logged_distance
        return float(np.sqrt(np.mean(e**2))) if len(e) else math.nan


def scored_periods(rec: TrialRecord, periods: int | None = None) -> int:
    """The scored periods a replay of ``rec`` covers: ``periods`` (None: all), at most the ones the log holds."""
    held = len(rec.boundaries()) - 1
    return held if periods is None else min(periods, held)


def replay(twin: TwinRobot, rec: TrialRecord, periods: int | None = None) -> Replay:
    """Command ``rec``'s goals on ``twin`` from rest at its start pose, through the warm-up and ``periods`` scored periods (None: all)."""
    bounds = rec.boundaries()[: scored_periods(rec, periods) + 1]
    last = int(bounds[-1])
    t = rec.t[: last + 1].astype(float)
    goal = rec.goal.astype(float)
    twin.reset(rec.start_pose())
    j = len(rec.joint_names)
    q = np.empty((last + 1, j))
    load = np.empty((last + 1, j))
    arc = np.empty(last + 1)
    bench = rec.header.get("bench") if is_bench_log(rec) else None
    with twin:
        hold = twin.commanded.goal.copy()
        if bench is not None:
            w = bench.get("speed_limit_rad_s")
            twin.command(hold, torque_limit=float(bench["torque_limit_nm"]), speed_limit=math.inf if w is None else float(w))
        for k in range(last + 1):
            twin.step_until(t[k] - t[0] - TIME_SLACK_S)
            state = twin.read()
            q[k] = state.position
            load[k] = state.effort
            arc[k] = twin.odometer.read().arc
            if k < last:
                g = goal[k]
                hold = np.where(np.isfinite(g), g, hold)
                twin.write(hold)
    # the twin's joints at each logged read time (linear between its ticks)
    tt = t - t[0]
    lq, lt = rec.q[: last + 1].astype(float), rec.q_t[: last + 1].astype(float) - t[0]
    err_sq, n = 0.0, 0
    for i in range(j):
        ok = np.isfinite(lq[:, i]) & np.isfinite(lt[:, i])
        if ok.any():
            e = np.interp(lt[ok, i], tt, q[:, i]) - lq[ok, i]
            err_sq += float(np.sum(e**2))
            n += int(ok.sum())
    logged = rec.arc.astype(float)
    load_sq, load_n = 0.0, 0
    if bench is not None:
        ll = rec.load[: last + 1].astype(float)
        ok = np.isfinite(ll)
        load_sq, load_n = float(np.sum((load[ok] - ll[ok]) ** 2)), int(ok.sum())
    return Replay(err_sq, n, np.diff(arc[bounds]), np.diff(logged[bounds]), load_sq, load_n)


def trial_loss(r: Replay, weights: tuple[float, float] = (1.0, 1.0)) -> float:
    """w_q (rms_q / 2 deg)^2 + w_d (rms_d / 1 cm)^2, + w_l (rms_l / 0.2 N m)^2 where a bench log's loads were logged (the module docstring)."""
    wq, wd = weights
    q = 0.0 if not r.q_n else (r.q_rms / SIGMA_Q_RAD) ** 2
    d = 0.0 if not len(r.period_distance) else (r.d_rms / SIGMA_D_M) ** 2
    load = 0.0 if not r.load_n else LOAD_WEIGHT * (r.load_rms / SIGMA_L_NM) ** 2
    return wq * q + wd * d + load

_RECORDS: list[TrialRecord] = []
_TWIN: dict[str, Any] = {"key": None, "twin": None}


def _init_pool_worker(records: list[TrialRecord]) -> None:
    """A pool worker: the terminal's Ctrl-C is the fit's to handle (no 'Process SpawnPoolWorker-1:' traceback), and it
    yields the CPU to the user's other work. Only pool workers renice: niceness cannot be lowered again, so an
    in-process fit (``workers=1``) would leave its caller (a session, a test process) at a lower priority for good."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(5)
    except OSError:
        pass
    _init_worker(records)


def _init_worker(records: list[TrialRecord]) -> None:
    global _RECORDS
    _RECORDS = records


def _physics_key(physics: TwinPhysics) -> str:
    d = physics.to_dict()
    d.pop("fit", None)
    return json.dumps(d, sort_keys=True)


def _worker_twin(morph_name: str, physics: TwinPhysics, lifted: bool = False) -> TwinRobot:
    key = morph_name + str(lifted) + _physics_key(physics)
    if _TWIN["key"] != key:
        if _TWIN["twin"] is not None:
            _TWIN["twin"].close()
        _TWIN["twin"], _TWIN["key"] = make_twin(morphology(morph_name), physics, lifted), key
    return _TWIN["twin"]


def _replay_task(task: tuple[TwinPhysics, int, int | None]) -> Replay:
    physics, index, periods = task
    rec = _RECORDS[index]
    return replay(_worker_twin(rec.morphology, physics, is_bench_log(rec)), rec, periods)


class Replayer:
    """Replays (physics, trial) pairs: in a spawned process pool (each worker holds the logs once), or here for one worker."""

    def __init__(self, records: Sequence[TrialRecord], workers: int = 1) -> None:
        self.records = list(records)
        self.workers = max(1, workers)
        self._pool = None
        if self.workers > 1:
            self._pool = multiprocessing.get_context("spawn").Pool(self.workers, initializer=_init_pool_worker, initargs=(self.records,))
        else:
            _init_worker(self.records)

    def run(self, tasks: Sequence[tuple[TwinPhysics, int, int | None]], done: Callable[[int], None] | None = None) -> list[Replay]:
        """Replay every task in order; ``done(n)`` after each finished one."""
        out: list[Replay] = []
        if self._pool is None:
            for task in tasks:
                out.append(_replay_task(task))
                if done:
                    done(1)
            return out
        chunk = max(1, len(tasks) // (4 * self.workers))
        for r in self._pool.imap(_replay_task, tasks, chunksize=chunk):
            out.append(r)
            if done:
                done(1)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        elif _TWIN["twin"] is not None:
            _TWIN["twin"].close()
            _TWIN["twin"], _TWIN["key"] = None, None

    def __enter__(self) -> Replayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def speed_of(r: Replay, rec: TrialRecord) -> float:
    """The twin's speed over the replayed scored periods (m/s)."""
    cfg = rec.trial_config()
    return float(np.sum(r.period_distance) / (len(r.period_distance) * cfg.timing.period))
