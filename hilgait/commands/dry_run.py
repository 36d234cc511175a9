"""``hilgait dry-run``: a short on-robot session through the whole hardware path, against the twin.

The real dynamixel-sdk driver talks to the virtual AX-18 bus, the real encoder
reader to the virtual encoder, the real ArUco tracker to synthetic frames, the
real Kalman filter fuses them, and the real asyncio runner drives it all. By
default in one process on simulated time (deterministic at any host load,
several times faster than real time); ``--realtime`` runs the rig process on
ptys in wall time instead. Faults can be injected (``--faults``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hilgait.commands import SESSION_DEFAULTS, add_reality_flag, add_session_flags, add_twin_flag, given_settings
from hilgait.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dry-run", help="a short session through the real driver, reader, tracker, filter and runner, against the twin")
    add_session_flags(p, {
        **SESSION_DEFAULTS, "pop": "6", "gens": "2", "periods": "4; the robot's default is 12", "warmup_periods": "1", "seed_from": "none", "rewalk": "3",
    })
    p.add_argument("--config", type=Path, default=None, help="take [safety] and [session] (and [rig].morphology) from this config; flags given win")
    p.add_argument("--faults", default="", help="e.g. drop=0.01,corrupt=0.01,heat=2:66,silent=20:2,encoder_dropout=5:0.3,lost_frames=0.05")
    p.add_argument(
        "--usb-latency-ms", type=float, default=None, metavar="MS",
        help="every bus reply MS later, as a USB adapter does (default 1: a 1 ms latency timer; 0 = none)",
    )
    p.add_argument(
        "--realtime", action="store_true",
        help="walk in real time: the virtual rig in its own process, on ptys (default: in process, on simulated time, same results at any host load)",
    )
    p.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-dryrun-<morphology>-<optimizer>-s<seed>)")
    p.add_argument("--no-live", action="store_true", help="plain output instead of the live operator view")
    add_reality_flag(p)
    p.add_argument("--rigs", type=int, default=None, metavar="N", help="N virtual rigs, one session (v1..vN, each in its own Ray actor, on --reality)")
    p.add_argument(
        "--realities", default=None, metavar="A.toml,B.toml",
        help="one virtual rig per reality file, comma-separated, named by the files' names: rigs that walk differently",
    )
    p.add_argument(
        "--rig-faults", action="append", default=[], metavar="RIG:SPEC",
        help="with --rigs/--realities: that rig's own faults, over --faults (e.g. v2:voltage=9.5, a flat battery; may repeat)",
    )
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="with --rigs/--realities: run the virtual rigs on that Ray cluster (default a local Ray)")
    add_twin_flag(p, "the session's twin (predictions, a bo prior; overrides [twin].file)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.session import SessionSpec, launch

    faults = args.faults if args.usb_latency_ms is None else ",".join(filter(None, (args.faults, f"usb_latency_ms={args.usb_latency_ms:g}")))
    if args.rigs is not None or args.realities is not None:
        return _fleet(args, faults)
    for flag, given in (("--ray", args.ray is not None), ("--rig-faults", bool(args.rig_faults))):
        if given:
            raise UserError(f"{flag} is for several virtual rigs", "add --rigs N or --realities A.toml,B.toml")
    spec = SessionSpec.dry_run(args.config, given_settings(args), faults, args.out, args.twin, args.reality, args.realtime)
    return launch(spec, live=not args.no_live)


def _fleet(args: argparse.Namespace, faults: str) -> int:
    """A dry run over several virtual rigs on simulated time (each its own actor, its own reality)."""
    from hilgait.trials.app.fleet import dry_run_rigs
    from hilgait.trials.app.session import SessionSpec, launch

    if args.realtime:
        raise UserError("--realtime runs one virtual rig", "several virtual rigs run on simulated time: drop --realtime")
    if args.rigs is not None and args.realities is not None:
        raise UserError("give --rigs N or --realities A.toml,B.toml, not both")
    if args.realities is not None and args.reality is not None:
        raise UserError("--realities gives each rig its reality: drop --reality")
    rigs = dry_run_rigs(args.rigs, args.realities, args.reality, args.rig_faults, faults)
    spec = SessionSpec.fleet(args.config, given_settings(args), args.out, args.twin, rigs=rigs, ray=args.ray, faults_text=faults)
    return launch(spec, live=not args.no_live)
