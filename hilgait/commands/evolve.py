"""``hilgait evolve``: a twin evolution session with a progress bar, journal, exports and plot."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from hilgait.morphology import MORPHOLOGIES
from hilgait.optimizer import OPTIMIZERS, Optimizer
from hilgait.trials.journal import Journal
from hilgait.trials.session import SessionSettings

SETTING_FLAGS = {"morphology": "morphology", "optimizer": "optimizer", "pop": "pop", "gens": "gens", "mutation": "mutation", "seed": "seed", "sigma0": "sigma0", "periods": "periods", "warmup": "warmup_periods"}


def add_backend_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 1 = serial)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help="evaluate on Ray: a cluster ADDRESS, or a local Ray when no address is given")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evolve", help="evolve a gait on the twin or on the robot (the paper's GA, CMA-ES or random search)")
    p.add_argument("--robot", choices=["twin", "dynamixel"], default=None, help="twin (default; parallel, faster than real time) or dynamixel (the rig, one trial at a time)")
    p.add_argument("--config", type=Path, default=None, help="rig and session config (TOML, docs/config.md); needed for --robot dynamixel")
    p.add_argument("--port", default=None, help="servo bus port (overrides [rig].port)")
    p.add_argument("--seed-from", type=Path, default=None, metavar="DIR", help="warm start: seed generation 0 with the best genomes of a twin session")
    p.add_argument("--no-live", action="store_true", help="on the robot: plain log lines instead of the live operator view")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default=None, help="default active")
    p.add_argument("--optimizer", choices=OPTIMIZERS, default=None, help="default ga")
    p.add_argument("--pop", type=int, default=None, help="population per generation (default 256, the paper's)")
    p.add_argument("--gens", type=int, default=None, help="generations (default 50, the paper's)")
    p.add_argument("--mutation", type=float, default=None, help="GA mutation probability p (default 0.5; the paper: 0.3, 0.5, 0.7)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 1)")
    p.add_argument("--sigma0", type=float, default=None, help="CMA-ES initial step size in genome units (default 0.25)")
    p.add_argument("--periods", type=int, default=None, help="scored gait periods per trial (default 12)")
    p.add_argument("--warmup", type=int, default=None, help="unscored warm-up periods per trial (default 2)")
    p.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-<morphology>-<optimizer>-s<seed>)")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR", help="continue the interrupted session in DIR with its own settings")
    add_backend_flags(p)
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> SessionSettings:
    given = {field: getattr(args, flag) for flag, field in SETTING_FLAGS.items() if getattr(args, flag) is not None}
    return replace(SessionSettings(), **given)


def evolve(folder: Path, settings: SessionSettings | None, workers: int | None = None, ray: str | None = None, show: bool = True) -> tuple[Journal, Optimizer, dict[str, Path]]:
    """Run (``settings`` given) or resume (``settings`` None) the session in ``folder``; export at the end."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from hilgait.trials.parallel import make_evaluator
    from hilgait.cli import UserError
    from hilgait.trials.session import TrialError, export_session, run_session

    journal = Journal.create(folder, settings.to_dict()) if settings is not None else Journal.open(folder)
    s = SessionSettings.from_dict(journal.settings())
    done_before = journal.count_trials()[0]
    gens = journal.generations()
    label = {"text": _describe(len(gens), s.gens, gens[-1] if gens else None)}
    evaluator = make_evaluator(s.morphology, s.trial_config(), workers, ray)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    try:
        with Progress(*columns, disable=not show, transient=False) as progress:
            task = progress.add_task(label["text"], total=s.pop * s.gens, completed=done_before)

            def on_trial(g: int, slot: int, outcome) -> None:
                progress.advance(task, 1 if outcome.valid else 0)

            def on_generation(g: int, stats: dict) -> None:
                progress.update(task, description=_describe(g + 1, s.gens, stats))

            opt = run_session(journal, evaluator, on_trial, on_generation)
    except TrialError as exc:
        raise UserError(f"{exc} (session {folder})") from None
    except KeyboardInterrupt:
        print(f"interrupted: continue with  hilgait evolve --resume {folder}")
        raise
    finally:
        evaluator.close()
    return journal, opt, export_session(journal)


def _describe(done: int, total: int, stats: dict | None) -> str:
    if stats is None:
        return f"gen {done}/{total}"
    return f"gen {done}/{total}  best {stats['best']:8.2f}  mean {stats['mean']:8.2f}"


def run(args: argparse.Namespace) -> int:
    if args.robot == "dynamixel" or args.config is not None or (args.resume is not None and _is_rig_session(args.resume)):
        return run_on_robot(args)
    if args.resume is not None:
        extra = [f"--{flag}" for flag in (*SETTING_FLAGS, "out") if getattr(args, flag) is not None]
        if extra:
            raise ValueError(f"--resume takes the settings stored in the session; drop {', '.join(extra)}")
        folder, settings = args.resume, None
    else:
        settings = settings_from_args(args)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        folder = args.out or Path("logs") / f"{stamp}-{settings.morphology}-{settings.optimizer}-s{settings.seed}"
    journal, opt, files = evolve(folder, settings, args.workers, args.ray)
    best = journal.best()
    print(f"stopped: {'; '.join(opt.stop())}")
    print(f"best fitness {best['fitness']:.2f} (distance {best['distance']:.3f} m, speed {best['speed']:.3f} m/s) at generation {best['generation']}")
    print(f"session folder: {folder}")
    print(f"plot: {files['fitness.png']}")
    print(f"best genome: {files['best.json']}")
    return 0


def _is_rig_session(folder: Path) -> bool:
    journal = Journal.open(folder)
    try:
        return journal.meta("config") is not None
    finally:
        journal.close()


def run_on_robot(args: argparse.Namespace) -> int:
    """``--robot dynamixel`` (or ``--config``): an on-robot session through the asyncio trial runner."""
    from hilgait.trials.config import load_config, parse_config
    from hilgait.trials.onrobot import resume_session, start_session
    from hilgait.trials.rigs import open_dry_run, open_hardware, open_twin

    if args.resume is not None:
        journal, cfg = resume_session(args.resume)
        folder = args.resume
    else:
        cfg = load_config(args.config) if args.config else parse_config({"rig": {"robot": args.robot or "dynamixel"}})
        overrides = {flag: getattr(args, flag) for flag in ("morphology",) if getattr(args, flag) is not None}
        session = {field: getattr(args, flag) for flag, field in SETTING_FLAGS.items() if flag != "morphology" and getattr(args, flag) is not None}
        if args.seed_from is not None:
            session["seed_from"] = str(args.seed_from)
        cfg = _override(cfg, overrides, session, args.robot, args.port)
        if cfg.rig.robot == "dynamixel" and not cfg.rig.port:
            raise ValueError("the robot needs its servo bus: --port PORT or [rig].port in --config")
        cal_text = Path(cfg.rig.calibration).read_text() if cfg.rig.calibration else ""
        folder = args.out or Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{cfg.rig.robot}-{cfg.rig.morphology}-{cfg.session.optimizer}-s{cfg.session.seed}"
        journal = start_session(folder, cfg, cal_text)
    dry = journal.meta("dry_run")
    if dry is not None:
        from hilgait.trials.rigs import faults_from_dict

        faults = faults_from_dict(dry)
        opener = lambda c: open_dry_run(c.rig.morphology, faults, c.safety)  # noqa: E731
    elif cfg.rig.robot == "twin":
        opener = lambda c: open_twin(c.rig.morphology)  # noqa: E731
    else:
        opener = lambda c: open_hardware(c, args.port)  # noqa: E731
    return finish_on_robot(journal, cfg, folder, opener, live=not args.no_live)


def finish_on_robot(journal, cfg, folder: Path, opener, live: bool) -> int:  # noqa: ANN001
    from hilgait.cli import UserError
    from hilgait.trials.onrobot import run_folder
    from hilgait.trials.rig_session import SessionStopped
    from hilgait.trials.session import TrialError

    try:
        opt, files = run_folder(journal, cfg, opener, live=live)
    except (SessionStopped, TrialError) as exc:
        raise UserError(f"{exc}; session kept in {folder}: continue with  hilgait evolve --resume {folder}") from None
    except KeyboardInterrupt:
        print(f"interrupted, torque off; continue with  hilgait evolve --resume {folder}")
        raise
    best = journal.best()
    valid, invalid = journal.count_trials()
    print(f"stopped: {'; '.join(opt.stop())}; {valid} valid and {invalid} invalid trials")
    if best is not None:
        print(f"best fitness {best['fitness']:.2f} (distance {best['distance']:.3f} m, speed {best['speed']:.3f} m/s) at generation {best['generation']}")
    print(f"session folder: {folder}")
    print(f"report: hilgait report {folder}")
    return 0


def _override(cfg, rig: dict, session: dict, robot: str | None, port: str | None):  # noqa: ANN001, ANN202
    """Command-line flags over the config file, validated again as a whole."""
    from hilgait.trials.config import parse_config
    from hilgait.trials.onrobot import config_to_dict

    d = config_to_dict(cfg)
    d["rig"].update(rig)
    if robot is not None:
        d["rig"]["robot"] = robot
    if port is not None:
        d["rig"]["port"] = port
    d["session"].update(session)
    return parse_config(d, "command line")
