"""``hilgait evolve``: a session on the twin (parallel, faster than real time) or on the robot (the asyncio runner)."""

from __future__ import annotations

import argparse
import contextlib
import signal
from collections.abc import Iterator
from pathlib import Path

from hilgait.commands import SESSION_DEFAULTS, SETTING_FLAGS, add_backend_flags, add_session_flags, add_twin_flag, check_workers, given_settings
from hilgait.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evolve", help="evolve a gait on the twin or on the robot (the paper's GA, CMA-ES, Bayesian optimization, ...)")
    p.add_argument(
        "--robot", choices=["twin", "dynamixel"], default=None,
        help="twin (default; parallel, faster than real time) or dynamixel (the rig, one trial at a time)",
    )
    p.add_argument("--config", type=Path, default=None, help="rig and session config (TOML, docs/config.md); needed for --robot dynamixel")
    p.add_argument("--port", default=None, help="servo bus port (overrides [rig].port)")
    p.add_argument("--no-live", action="store_true", help="on the robot: plain log lines instead of the live operator view")
    p.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-<twin or dynamixel>-<morphology>-<optimizer>-s<seed>)")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR", help="continue the interrupted session in DIR with its own settings")
    add_session_flags(p, {
        **SESSION_DEFAULTS, "pop": "256, the paper's; 24 on the robot", "gens": "50, the paper's; 20 on the robot", "periods": "12",
        "warmup_periods": "2", "seed_from": "none", "rewalk": "3 on the robot, 0 on the twin",
    })
    add_backend_flags(p)
    p.add_argument(
        "--rigs", default=None, metavar="A.toml,B.toml",
        help="several robots, one session: each rig's config, comma-separated (a local Ray, one actor per rig); with --resume: the rigs "
        "(names or configs) of the session to go on with (default all)",
    )
    add_twin_flag(p, "the twin the session evolves on (--robot twin) or predicts with (overrides [twin].file)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.session import FLEET, TWIN, SessionSpec, launch

    given = given_settings(args)
    check_workers(args.workers)
    if args.resume is not None:
        extra = [f"--{flag.replace('_', '-')}" for flag in (*SETTING_FLAGS, "out", "config", "twin") if getattr(args, flag) is not None]
        if extra:
            raise UserError(f"--resume takes the settings stored in the session; drop {', '.join(extra)}")
        spec = SessionSpec.resume(args.resume, args.port, args.workers, args.ray, _names(args.rigs))
    elif args.rigs is not None:
        if args.config is not None or args.port is not None:
            raise UserError("--rigs takes each rig's own config; drop --config and --port", "put each rig's port and [session] in its file")
        spec = SessionSpec.fleet(None, given, args.out, args.twin, configs=tuple(Path(n) for n in _names(args.rigs) or ()), ray=args.ray)
    elif args.ray is not None and (args.robot == "dynamixel" or args.config is not None):  # the rigs served on that cluster
        if args.ray == "local":
            raise UserError("--ray without an address on the robot: no rig is served on a new local Ray", "give the cluster's ADDRESS, or --rigs A.toml,B.toml")
        spec = SessionSpec.fleet(args.config, given, args.out, args.twin, ray=args.ray)
    elif args.robot == "dynamixel" or args.config is not None:
        spec = SessionSpec.rig(args.config, {**given, "robot": args.robot}, args.port, args.out, args.twin)
    else:
        spec = SessionSpec.twin(given, args.twin, args.out, args.workers, args.ray)
    # the robot's path has its own SIGTERM (the driver turns it into SystemExit, torque off first)
    with _sigterm_as_interrupt() if spec.walker in (TWIN, FLEET) else contextlib.nullcontext():
        return launch(spec, live=not args.no_live)


def _names(text: str | None) -> tuple[str, ...] | None:
    """``--rigs a,b``: the names or files, in order; a name twice is refused."""
    if text is None:
        return None
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UserError("--rigs: no rig given", "give each rig's config (or, with --resume, its name), comma-separated")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise UserError(f"--rigs: {twice[0]} is given twice", "give each rig once")
    return names


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """A twin session ends on SIGTERM as on Ctrl-C (journal closed, workers stopped, the resume hint printed), not
    killed mid-write with its pool orphaned; the robot's path has its own (the driver turns SIGTERM into SystemExit)."""

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
