"""One front door for every session: a ``SessionSpec`` says once what the session is, ``launch`` runs it.

A spec is made by ``SessionSpec.twin`` (a new session on the twin's
evaluators: serial, pool or Ray), ``SessionSpec.rig`` (a new session through
the on-robot runner: the robot, or the twin behind it), ``SessionSpec.dry_run``
(the virtual rig) or ``SessionSpec.resume`` (any of them, from its journal,
read once). Each reads its config file or journal once and refuses bad input
before anything is written. ``launch`` opens the rig when there is one,
creates or opens the journal, runs the session loop, exports, and prints the
one summary every session ends with (``summary.print_summary``). The folder
name of a new session is ``journal.session_folder``'s, for every kind.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hilgait.errors import UserError
from hilgait.sim_twin.faults import Faults, parse_faults
from hilgait.sim_twin.reality import describe_reality
from hilgait.trials.app import onrobot
from hilgait.trials.app.evolve import evolve
from hilgait.trials.app.physics_files import read_reality, reality_meta, stored_reality, with_config_twin, with_twin_file
from hilgait.trials.app.rigs import DRY_RUN_FAULTS
from hilgait.trials.app.summary import print_summary
from hilgait.trials.session.config import Config, load_config
from hilgait.trials.session.journal import Journal, check_new_folder, session_folder
from hilgait.trials.session.settings import SessionSettings
from hilgait.trials.session.warmstart import with_seeds

TWIN, RIG = "twin", "rig"  # who walks the trials: the twin's evaluators, or the on-robot runner (robot, dry run, twin behind it)


@dataclass(frozen=True)
class SessionSpec:
    """A session described once: where it is kept, its settings and rig config, who walks it and how to start it."""

    folder: Path
    config: Config  # the settings are config.session; [rig], [safety] and [twin] matter to a rig session
    walker: str  # TWIN or RIG
    opener: onrobot.RigOpener | None = None  # RIG: how to open the robot, the virtual rig or the twin behind the runner
    create: Callable[[], Journal] | None = None  # a new RIG session: makes the folder once the rig has opened
    workers: int | None = None  # TWIN: local worker processes (None: all cores)
    ray: str | None = None  # TWIN: a Ray address, "local" or "auto"
    resumed: bool = False
    notes: tuple[str, ...] = field(default=())  # printed when the session starts (what a dry run walks, a resume's clock)

    @property
    def settings(self) -> SessionSettings:
        return self.config.session

    @classmethod
    def twin(cls, given: dict[str, Any], twin: Path | None, out: Path | None, workers: int | None, ray: str | None) -> SessionSpec:
        """A new session on the twin's evaluators (``evolve --robot twin``), flags over the defaults."""
        s = with_twin_file(SessionSettings().with_values(**given), twin)
        return cls(session_folder(out, s, "twin"), Config(session=s), TWIN, workers=workers, ray=ray)  # evolve() checks the folder first

    @classmethod
    def rig(
        cls, config: Path | None, given: dict[str, Any], port: str | None, out: Path | None, twin: Path | None = None,
        design: onrobot.Design | None = None,
    ) -> SessionSpec:
        """A new session through the on-robot runner (``evolve --config`` / ``--robot dynamixel``); flags win over the file."""
        cfg = load_config(config) if config else Config()
        cfg = with_config_twin(onrobot.with_flags(cfg, given, port), str(config) if config else "config", twin)
        if cfg.session.robot == "dynamixel" and not cfg.rig.port:
            raise UserError("the robot needs its servo bus", "give --port PORT or [rig].port in --config")
        cal_text = onrobot.calibration_text(cfg)
        cfg = Config(cfg.rig, cfg.safety, onrobot.designed(with_seeds(cfg.session), design), cfg.twin)
        folder = session_folder(out, cfg.session, cfg.session.robot)
        check_new_folder(folder)
        return cls(
            folder, cfg, RIG, opener=onrobot.opener_for(cfg, port, calibration_text=cal_text),
            create=lambda: onrobot.start_session(folder, cfg, cal_text),
        )

    @classmethod
    def dry_run(
        cls, config: Path | None, given: dict[str, Any], faults_text: str, out: Path | None, twin: Path | None = None,
        reality: Path | None = None, realtime: bool = False, design: onrobot.Design | None = None,
    ) -> SessionSpec:
        """A new dry run (``hilgait dry-run``, ``twin record --dry-run``): the hardware path against the virtual rig.

        ``reality``: the virtual rig's physics file (journaled: a resumed dry run faces the same rig); ``realtime``: the
        rig process on ptys in wall time instead of the in-process rig on simulated time (journaled as its clock).
        """
        faults = parse_faults(faults_text, DRY_RUN_FAULTS)
        rig_physics = read_reality(reality, "--reality") if reality is not None else None
        cfg = load_config(config, base=onrobot.DRY_RUN_DEFAULTS) if config else Config(session=onrobot.DRY_RUN_DEFAULTS)
        cfg = with_config_twin(onrobot.with_flags(cfg, {**given, "robot": "dynamixel"}, "virtual"), str(config) if config else "config", twin)
        cfg = Config(cfg.rig, cfg.safety, onrobot.designed(with_seeds(cfg.session), design), cfg.twin)
        s = cfg.session
        folder = session_folder(out, s, "dryrun")
        check_new_folder(folder)
        clock = onrobot.WALL if realtime else onrobot.SIMULATED
        note = (
            f"dry run: {s.describe()}, {s.periods} scored periods a trial, faults: {faults_text or 'none'}, "
            + ("real time (the rig process on ptys)" if realtime else "simulated time")
            + (f", reality: {describe_reality(rig_physics)}" if rig_physics is not None else "")
        )
        return cls(
            folder, cfg, RIG, opener=onrobot.opener_for(cfg, dry_run=faults, reality=rig_physics, realtime=realtime),
            create=lambda: onrobot.start_session(folder, cfg, dry_run=faults.to_dict(), **{onrobot.CLOCK: clock}, **reality_meta(rig_physics)),
            notes=(note,),
        )

    @classmethod
    def resume(cls, folder: Path, port: str | None = None, workers: int | None = None, ray: str | None = None) -> SessionSpec:
        """Any session, from its journal (read once): its settings, rig config, calibration, faults, reality and clock."""
        with Journal.open(folder) as journal:
            stored = journal.meta("config")
            if stored is None:  # a session on the twin's evaluators
                return cls(folder, Config(session=journal.settings), TWIN, workers=workers, ray=ray, resumed=True)
            cfg = onrobot.config_of(journal)
            dry = journal.meta("dry_run")
            cal_text = journal.meta("calibration") or None
            reality = stored_reality(journal)
            clock = journal.meta(onrobot.CLOCK)
        # A dry run resumes on the path it started on (journals from before the simulated path were real time).
        notes = (f"resuming the dry run in {folder} on {'simulated' if clock == onrobot.SIMULATED else 'real'} time, as it started",) if dry else ()
        opener = onrobot.opener_for(cfg, port, Faults.from_dict(dry) if dry is not None else None, cal_text, reality, realtime=clock != onrobot.SIMULATED)
        return cls(folder, cfg, RIG, opener=opener, resumed=True, notes=notes)


def launch(spec: SessionSpec, live: bool = True) -> int:
    """Run the session ``spec`` describes to its end (or its stop), export, and print its summary."""
    for note in spec.notes:
        print(note)
    if spec.walker == TWIN:
        journal, opt, files = evolve(spec.folder, None if spec.resumed else spec.settings, spec.workers, spec.ray)
        with journal:
            print_summary(journal, opt, [f"plot: {files['fitness.png']}", f"best genome: {files['best.json']}"])
        return 0
    assert spec.opener is not None
    return onrobot.run(spec.folder, spec.config, spec.opener, live, spec.create)


