"""On-robot sessions from start to end: config checks, the journal, the rig, the live view, the exports.

Order matters for "nothing is lost": a broken config (or a missing port,
calibration or sensor) is refused before any folder exists; the journal keeps
the settings, the rig config and the calibration it ran with, so ``--resume``
needs nothing else. The same path runs on the rig, in a dry run (the virtual
rig; its faults stored in the journal) and on the twin through the runner.
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hilgait.errors import UserError
from hilgait.optimizer import Optimizer
from hilgait.robot.readplan import BusTooSlow
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.sim_twin.reality import Reality
from hilgait.trials.app.export import export_session
from hilgait.trials.app.hardware import Rig, open_dry_run, open_hardware, open_twin
from hilgait.trials.app.live import live_view
from hilgait.trials.app.physics_files import session_physics
from hilgait.trials.app.prior import twin_prior
from hilgait.trials.app.summary import prior_line, prior_short, summary_lines
from hilgait.trials.evaluation.predict import SpeedPredictor
from hilgait.trials.evaluation.robot import RigEvaluator, SessionStopped
from hilgait.trials.evaluation.view import SessionView
from hilgait.trials.session.config import Config
from hilgait.trials.session.journal import JOURNAL, Journal
from hilgait.trials.session.loop import PRIOR, TrialError, open_optimizer, prior_stats, run_session
from hilgait.trials.session.settings import SessionSettings, on_robot_defaults

CLOCK, SIMULATED, WALL = "clock", "simulated", "wall"  # the journal meta of a dry run: which clock it runs on (it resumes on the same)
DRY_RUN_DEFAULTS = on_robot_defaults().with_values(pop=6, gens=2, periods=4, warmup_periods=1)  # a few minutes


def start_session(folder: Path, cfg: Config, calibration_text: str = "", **meta: Any) -> Journal:
    """A new session folder holding the settings, the rig config, the calibration used and a bo twin prior (one atomic write)."""
    if cfg.session.prior == "twin" and PRIOR not in meta:
        meta[PRIOR] = twin_prior(cfg.session).to_json()  # walked on the twin before the rig session starts
    return Journal.create(folder, cfg.session, {"config": cfg.rig_dict(), "calibration": calibration_text, **meta})


def run_rig_session(journal: Journal, rig: Rig, cfg: Config, live: bool = True, commands: queue.Queue[str] | None = None) -> Optimizer:
    """Evolve on the rig (or a dry run) until done; every trial journaled; raises ``SessionStopped`` to pause it."""
    s = journal.settings
    valid, _ = journal.count_trials()
    where = f"dry run (virtual rig, {'simulated' if rig.simulated else 'real'} time)" if rig.handle is not None else f"on the {s.robot}"
    opt = open_optimizer(journal)
    gens = opt.generations  # bo's from its trial budget, which may not be pop x gens
    view = SessionView(
        title=f"hilgait: {s.morphology}, {s.optimizer}, pop {s.pop} x {gens}, {where}",
        generations=gens, joint_names=rig.robot.morphology.joint_names, remaining_trials=max(0, s.pop * gens - valid),
        generation=min(len(journal.generations()), gens - 1),  # a resumed session in its re-walks: the last generation, not one past it
        prior=prior_short(prior_stats(opt)),  # a bo prior's weight and rank correlation (a resumed session's so far)
    )
    commands = commands if commands is not None else queue.Queue()
    # the twin's prediction of every trial's speed, in a worker process beside the rig (not for a session on the twin itself)
    # (on simulated time in this process, as the trial starts: the journal must not depend on the host's load)
    predictor = SpeedPredictor(s.morphology, s.trial_config(), session_twin_physics(s), inline=rig.simulated) if s.robot != "twin" else None
    evaluator = RigEvaluator(
        rig.robot, rig.odometer, journal, s.trial_config(), cfg.safety, move_s=s.move_s, reference_every=s.reference_every,
        reevaluate_elite=s.reevaluate_elite, view=view, commands=commands, prepare=rig.prepare, predictor=predictor,
    )
    evaluator.generation = len(journal.generations())
    best = journal.best()
    if best is not None:  # a resumed session shows its best so far, not a blank
        view.best_fitness, view.best_speed = best["fitness"], best["speed"]

    def on_generation(g: int, stats: dict[str, float]) -> None:
        view.generation = min(g + 1, gens - 1)
        view.prior = prior_short(stats)
        explained = prior_line(stats)
        if explained is not None:
            view.event(explained)  # without the live view: one line per generation
        evaluator.on_generation(g, s.optimizer)

    with live_view(view, commands, enabled=live):
        try:
            return run_session(journal, evaluator, on_generation=on_generation)
        finally:
            evaluator.close()  # torque off on every way out


def session_twin_physics(s: SessionSettings) -> TwinPhysics:
    """The twin the session's predictions use: its stored twin physics (``--twin``, ``[twin] file``), else the default twin."""
    return session_physics(s)


@dataclass(frozen=True)
class RigChoice:
    """Which rig a session's trials walk on, as data (a spec holds it; ``open_rig`` opens it): the robot on ``port``
    (else ``[rig].port``), a dry run's virtual rig (its ``faults``, its ``reality`` physics, ``realtime`` or simulated
    time), or the session's twin behind the runner (``robot = "twin"``)."""

    port: str | None = None
    faults: Faults | None = None  # a dry run's: the virtual rig
    reality: Reality | None = None  # a dry run's virtual rig's own physics (None: the twin's)
    realtime: bool = False  # a dry run on ptys in wall time, instead of in process on simulated time
    calibration_text: str | None = None  # the calibration a session journaled; None reads [rig].calibration


def open_rig(cfg: Config, choice: RigChoice) -> contextlib.AbstractContextManager[Rig]:
    """The rig ``choice`` names, for the session ``cfg`` describes; closed (torque off) on the way out."""
    if choice.faults is not None:
        return open_dry_run(cfg.session.morphology, choice.faults, cfg.safety, reality=choice.reality or TwinPhysics(), realtime=choice.realtime)
    if cfg.session.robot == "twin":
        return open_twin(cfg.session.morphology, physics=session_physics(cfg.session))
    return open_hardware(cfg, choice.port, choice.calibration_text)


Design = Callable[[SessionSettings], tuple[tuple[float, ...], ...]]  # a fixed design of genomes for the settings (``twin record``)


def designed(s: SessionSettings, design: Design | None) -> SessionSettings:
    """The settings with ``design``'s genomes as the first generation's (``twin record``), or as they are."""
    return s if design is None else s.with_values(seed_genomes=design(s))


def run(
    folder: Path, cfg: Config, choice: RigChoice, live: bool, journal: Journal | None = None, meta: dict[str, Any] | None = None,
) -> list[str]:
    """Open the rig, then write the new session folder (with ``meta``) or take the resumed ``journal``, run the session
    to its end or its stop, export, and close the journal; the session's summary comes back, one line a string.

    The rig is opened first: a missing port, sensor or calibration is refused before any folder exists.
    """
    opened: list[Rig] = []
    started = time.monotonic()
    try:
        try:  # the journal closed on every way out
            with open_rig(cfg, choice) as rig:
                opened.append(rig)
                journal = journal if journal is not None else start_session(folder, cfg, choice.calibration_text or "", **(meta or {}))
                try:
                    opt = run_rig_session(journal, rig, cfg, live=live)
                except BaseException:
                    _export_quietly(journal)  # the CSVs and best.json as far as the session got; the error goes on
                    raise
                export_session(journal)
                more = [f"report: hilgait report {folder}"]
                if isinstance(rig.handle, SimRig):
                    simulated, wall = rig.handle.clock.now(), time.monotonic() - started
                    more.insert(0, f"simulated time: {simulated:.0f} s in {wall:.0f} s of wall time ({simulated / max(wall, 1e-9):.1f}x real time)")
                return summary_lines(journal, opt, more)
        finally:
            if journal is not None:
                journal.close()
    except (SessionStopped, TrialError) as exc:
        raise UserError(str(exc), f"session kept in {folder}: continue with  hilgait evolve --resume {folder}") from None
    except BusTooSlow as exc:
        where = opened[0] if opened else None
        virtual = (where is not None and where.handle is not None) or _is_pty(cfg.rig.port)
        kind = "simulated" if where is not None and where.simulated else "virtual" if virtual else "hardware"
        usb_ms = where.handle.faults.usb_latency_ms if where is not None and isinstance(where.handle, SimRig) else 0.0
        resume = f"continue with  hilgait evolve --resume {folder}" if (folder / JOURNAL).exists() else ""
        raise UserError(exc.message, bus_too_slow_hint(kind, exc.hint, os.getloadavg()[0], os.cpu_count() or 1, usb_ms, resume)) from None
    except KeyboardInterrupt:
        if (folder / JOURNAL).exists():
            print(f"interrupted, torque off; continue with  hilgait evolve --resume {folder}")
        raise
    except SystemExit as exc:  # SIGTERM, which the driver turns into SystemExit(128 + SIGTERM) once torque is off
        if exc.code == 128 + signal.SIGTERM and (folder / JOURNAL).exists():
            print(f"stopped by SIGTERM, torque off; continue with  hilgait evolve --resume {folder}")
        raise


def bus_too_slow_hint(kind: str, fix: str, load: float, cores: int, usb_ms: float, resume: str) -> str:
    """What to do about a bus too slow for the safety checks, by where the bus is, and how to go on when a session exists.

    ``kind``: "hardware" (a USB adapter: its latency timer, the servos' return delay), "virtual" (the virtual rig on ptys,
    served in real time by this host: the host is the slow part), "simulated" (the dry run's modeled USB time).
    """
    if kind == "virtual":
        what = (
            f"the servos are the virtual rig on this computer, not a USB adapter: the host is too busy to serve them in real time "
            f"(load average {load:.1f} on {cores} core{'s' if cores != 1 else ''}); close other programs and try again, "
            "or dry-run on simulated time (`hilgait dry-run` without --realtime), which no load can slow"
        )
    elif kind == "simulated":
        what = (
            f"the dry run models {usb_ms:g} ms of USB time a reply (--usb-latency-ms): a real adapter that slow could not keep the "
            "safety checks either; on the robot set its latency timer to 1 ms, here use --usb-latency-ms 1"
        )
    else:
        what = fix
    return f"{what}; then {resume}" if resume else what


def _is_pty(port: str | None) -> bool:
    """A servo port that is a pseudo-terminal (``virtual-bus --link``'s servos): the virtual rig, not hardware."""
    return bool(port) and os.path.realpath(str(port)).startswith("/dev/pts/")


def calibration_text(cfg: Config) -> str:
    """The calibration file's text, journaled with the session (a resume uses its copy, wherever it runs)."""
    if not cfg.rig.calibration:
        return ""
    try:
        return Path(cfg.rig.calibration).read_text(encoding="utf-8")
    except OSError as exc:
        raise UserError(
            f"[rig].calibration: cannot read {cfg.rig.calibration!r} ({exc.strerror})", "fix the path, or run `hilgait calibrate` to make the file",
        ) from None


def _export_quietly(journal: Journal) -> None:
    if journal.count_trials() == (0, 0):
        return
    try:
        export_session(journal)
    except Exception as exc:  # never hide why the session stopped behind an export problem
        print(f"(could not export the session files: {exc})")
