"""One front door for every session: a ``SessionSpec`` says once what the session is, ``launch`` runs it.

A spec is made by ``SessionSpec.twin`` (a new session on the twin's
evaluators: serial, pool or Ray), ``SessionSpec.rig`` (a new session through
the on-robot runner: the robot, or the twin behind it), ``SessionSpec.dry_run``
(the virtual rig), ``SessionSpec.fleet`` (several rigs: robots, virtual rigs or
the rigs served on a Ray cluster) or ``SessionSpec.resume`` (any of them, from its journal).
A spec carries what was parsed, so nothing after it reads a file again: the
settings merged once (flags over the config file over the defaults, the twin
file and the warm start read in), the rig config, the rig to open as data,
the journal meta a new session stores, and a resumed session's journal,
opened once. Every new session's folder is refused, when it cannot take a
session, before anything starts. ``launch`` takes the runner for the spec's
walker from one table (``RUNNERS``), which opens the rig or the evaluators,
creates the journal or takes the resumed one, runs the session loop and
exports; ``launch`` then prints the one summary every session ends with
(``summary.summary_lines``). The folder name of a new session is
``journal.session_folder``'s, for every kind.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from hilgait.errors import UserError
from hilgait.sim_twin.faults import Faults, parse_faults
from hilgait.sim_twin.reality import describe_reality
from hilgait.trials.app import fleet as fleets
from hilgait.trials.app import onrobot
from hilgait.trials.app.evolve import twin_session
from hilgait.trials.app.export import export_session
from hilgait.trials.app.hardware import DRY_RUN_FAULTS
from hilgait.trials.app.physics_files import read_reality, reality_meta, stored_reality, with_config_twin
from hilgait.trials.app.summary import summary_lines
from hilgait.trials.session.config import Config, merged_config, parse_config
from hilgait.trials.session.journal import Journal, check_new_folder, session_folder
from hilgait.trials.session.loop import finished_optimizer
from hilgait.trials.session.settings import SessionSettings
from hilgait.trials.session.warmstart import with_seeds

TWIN, RIG, FLEET = "twin", "rig", "fleet"  # who walks the trials: the twin's evaluators, the on-robot runner (robot, dry run, twin behind it), several rigs


@dataclass(frozen=True)
class SessionSpec:
    """A session described once: where it is kept, its settings and rig config, who walks it and on which rig."""

    folder: Path
    config: Config  # the settings are config.session; [rig], [safety] and [twin] matter to a rig session
    walker: str  # TWIN or RIG
    rig_choice: onrobot.RigChoice = onrobot.RigChoice()  # RIG: the robot on its port, the virtual rig or the twin behind the runner
    meta: dict[str, Any] = field(default_factory=dict)  # a new dry run's journal meta beside its config: its faults, clock and reality
    journal: Journal | None = None  # a resumed session's journal, opened once; launch closes it
    workers: int | None = None  # TWIN: local worker processes (None: all cores)
    ray: str | None = None  # TWIN: a Ray address, "local" or "auto"
    notes: tuple[str, ...] = ()  # printed when the session starts (what a dry run walks, a resume's clock)
    rigs: tuple[fleets.RigSpec, ...] = ()  # FLEET: the rigs to open (none with ``ray``: the rigs served on that cluster)

    @property
    def settings(self) -> SessionSettings:
        return self.config.session

    @classmethod
    def twin(
        cls, given: dict[str, Any], twin: Path | None, out: Path | None, workers: int | None, ray: str | None,
        base: SessionSettings = SessionSettings(), kind: str = "twin",
    ) -> SessionSpec:
        """A new session on the twin's evaluators, ``given`` over ``base``: ``evolve --robot twin`` (flags over the
        defaults) or ``demo`` (its own settings; ``kind`` names the folder)."""
        cfg, folder = _new(Config(session=base.with_values(**given)), "config", twin, out, kind)
        return cls(folder, cfg, TWIN, workers=workers, ray=ray)

    @classmethod
    def rig(
        cls, config: Path | None, given: dict[str, Any], port: str | None, out: Path | None, twin: Path | None = None,
        design: onrobot.Design | None = None,
    ) -> SessionSpec:
        """A new session through the on-robot runner (``evolve --config`` / ``--robot dynamixel``); flags win over the file."""
        cfg = merged_config(config, None, given, port)
        if cfg.session.robot == "dynamixel" and not cfg.rig.port:
            raise UserError("the robot needs its servo bus", "give --port PORT or [rig].port in --config")
        cfg, folder = _new(cfg, str(config) if config else "config", twin, out, cfg.session.robot, design)
        return cls(folder, cfg, RIG, onrobot.RigChoice(port, calibration_text=onrobot.calibration_text(cfg)))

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
        merged = merged_config(config, onrobot.DRY_RUN_DEFAULTS, {**given, "robot": "dynamixel"}, "virtual")
        cfg, folder = _new(merged, str(config) if config else "config", twin, out, "dryrun", design)
        s = cfg.session
        clock = onrobot.WALL if realtime else onrobot.SIMULATED
        note = (
            f"dry run: {s.describe()}, {s.periods} scored periods a trial, faults: {faults_text or 'none'}, "
            + ("real time (the rig process on ptys)" if realtime else "simulated time")
            + (f", reality: {describe_reality(rig_physics)}" if rig_physics is not None else "")
        )
        meta = {"dry_run": faults.to_dict(), onrobot.CLOCK: clock, **reality_meta(rig_physics)}
        return cls(folder, cfg, RIG, onrobot.RigChoice(None, faults, rig_physics, realtime), meta, notes=(note,))

    @classmethod
    def fleet(
        cls, config: Path | None, given: dict[str, Any], out: Path | None, twin: Path | None, rigs: tuple[fleets.RigSpec, ...] | None = None,
        configs: tuple[Path, ...] = (), ray: str | None = None, faults_text: str | None = None,
    ) -> SessionSpec:
        """A new session over several rigs: robots from their ``configs`` (``evolve --rigs a.toml,b.toml``; the first one's
        [session] and [twin] are the session's), virtual ``rigs`` (``dry-run --rigs N``; ``faults_text`` their faults), or
        the rigs served at ``ray`` (``evolve --ray ADDRESS``; ``config`` holds the session's settings)."""
        dry = faults_text is not None
        if configs:
            specs = tuple(fleets.hardware_rigs(configs, given))
            config = configs[0]
        merged = merged_config(config, onrobot.DRY_RUN_DEFAULTS if dry else None, {**given, "robot": "dynamixel"}, "virtual" if dry else None)
        cfg, folder = _new(merged, str(config) if config else "config", twin, out, "dryrun" if dry else "fleet")
        meta: dict[str, Any] = {}
        notes: tuple[str, ...] = ()
        if dry:
            faults = parse_faults(faults_text or "", DRY_RUN_FAULTS)
            specs = tuple(fleets.virtual_rigs(cfg, faults, rigs or ()))
            meta = {"dry_run": faults.to_dict(), onrobot.CLOCK: onrobot.SIMULATED}
            notes = (f"dry run on {len(specs)} virtual rigs ({', '.join(r.name for r in specs)}): {cfg.session.describe()}, simulated time",)
        elif not configs:
            specs = ()
        else:
            specs = tuple(replace(r, config=Config(r.config.rig, r.config.safety, cfg.session, r.config.twin)) for r in specs)
        if specs:
            fleets.check_fleet(specs)
        return cls(folder, cfg, FLEET, meta=meta, ray=ray, notes=notes, rigs=specs)

    @classmethod
    def resume(
        cls, folder: Path, port: str | None = None, workers: int | None = None, ray: str | None = None, rigs: tuple[str, ...] | None = None,
    ) -> SessionSpec:
        """Any session, from its journal (opened once, kept open for ``launch``): its settings, rig config, calibration,
        faults, reality and clock; a fleet's with all its rigs or the subset ``rigs``."""
        journal = Journal.open(folder)
        if journal.meta(fleets.FLEET) is not None:
            try:
                specs = tuple(fleets.stored_fleet(journal, rigs))
                if not specs and ray is None:
                    raise UserError(f"{folder} is a session over served rigs", "resume it with --ray ADDRESS, the cluster they are served on")
                cfg = parse_config(journal.meta("config"), f"{folder} (stored config)", base=journal.settings)
            except BaseException:
                journal.close()
                raise
            names = ", ".join(r.name for r in specs) or f"the rigs served at {ray}"
            return cls(folder, cfg, FLEET, journal=journal, ray=ray, rigs=specs, notes=(f"resuming the session in {folder} on {names}",))
        if rigs is not None:
            journal.close()
            raise UserError(f"--rigs: {folder} is a session on one rig", "resume it without --rigs")
        try:
            stored = journal.meta("config")
            if stored is None:  # a session on the twin's evaluators
                return cls(folder, Config(session=journal.settings), TWIN, journal=journal, workers=workers, ray=ray)
            cfg = parse_config(stored, f"{folder} (stored config)", base=journal.settings)
            dry = journal.meta("dry_run")
            clock = journal.meta(onrobot.CLOCK)
            faults = Faults.from_dict(dry) if dry is not None else None
            choice = onrobot.RigChoice(port, faults, stored_reality(journal), clock != onrobot.SIMULATED, journal.meta("calibration") or None)
        except BaseException:
            journal.close()
            raise
        # A dry run resumes on the clock it started on (a journal without a clock is a real-time dry run's).
        notes = (f"resuming the dry run in {folder} on {'simulated' if clock == onrobot.SIMULATED else 'real'} time, as it started",) if dry else ()
        return cls(folder, cfg, RIG, choice, journal=journal, notes=notes)


def _new(cfg: Config, source: str, twin: Path | None, out: Path | None, kind: str, design: onrobot.Design | None = None) -> tuple[Config, Path]:
    """A new session's config with its files read in once (the twin: ``--twin`` or ``[twin].file``; the warm start's
    genomes: ``seed_from``; ``twin record``'s design), and its folder (``--out``, or the one formula), refused before
    anything starts if it cannot take a session."""
    cfg = with_config_twin(cfg, source, twin)
    session = with_seeds(cfg.session)
    folder = session_folder(out, session, kind)
    check_new_folder(folder)
    return Config(cfg.rig, cfg.safety, onrobot.designed(session, design), cfg.twin), folder


Runner = Callable[[SessionSpec, bool], list[str]]  # runs the session the spec describes; its summary's lines


def _on_twin(spec: SessionSpec, live: bool) -> list[str]:
    """A session on the twin's evaluators: serial, pool or Ray, with a progress bar."""
    journal, opt, files = twin_session(spec.folder, spec.settings, spec.workers, spec.ray, journal=spec.journal)
    with journal:
        return summary_lines(journal, opt, [f"plot: {files['fitness.png']}", f"best genome: {files['best.json']}"])


def _on_rig(spec: SessionSpec, live: bool) -> list[str]:
    """A session through the on-robot runner: the rig opened first, then the journal created (or the resumed one taken)."""
    return onrobot.run(spec.folder, spec.config, spec.rig_choice, live, spec.journal, spec.meta)


def _on_fleet(spec: SessionSpec, live: bool) -> list[str]:
    """A session over several rigs: the fleet opened (a local Ray, or the cluster at ``--ray``), then the journal."""
    return fleets.run_fleet(spec.folder, spec.config, spec.rigs, spec.ray, spec.journal, spec.meta, live)


RUNNERS: dict[str, Runner] = {TWIN: _on_twin, RIG: _on_rig, FLEET: _on_fleet}  # who walks the trials -> how its session runs


def _finished(spec: SessionSpec) -> list[str] | None:
    """A resumed rig or fleet session with nothing left to walk: its summary, without opening a rig (no servo powered, no
    Ray started for nothing), and its journal closed. None for every other session (its runner takes the journal open)."""
    journal = spec.journal
    if journal is None or spec.walker == TWIN:
        return None
    try:
        opt = finished_optimizer(journal)
        if opt is None:
            return None
        export_session(journal)  # as the session's end did (again, in case it was cut between its last walk and its export)
        lines = summary_lines(journal, opt, [f"report: hilgait report {spec.folder}"])
    except BaseException:
        journal.close()
        raise
    journal.close()
    return [f"{spec.folder}: the session has ended, nothing is left to walk (the rig was not opened)", *lines]


def launch(spec: SessionSpec, live: bool = True) -> int:
    """Run the session ``spec`` describes to its end (or its stop), export, and print its summary."""
    for note in spec.notes:
        print(note)
    lines = _finished(spec)
    for line in lines if lines is not None else RUNNERS[spec.walker](spec, live):
        print(line)
    return 0
