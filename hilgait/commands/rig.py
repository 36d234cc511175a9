"""``hilgait rig serve``: one rig behind a Ray actor, for sessions over several rigs (``evolve --ray ADDRESS``)."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from hilgait.commands import add_reality_flag


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="serve this computer's rig to sessions over several rigs (on a Ray cluster)")
    actions = p.add_subparsers(dest="rig_command", required=True, metavar="ACTION")
    s = actions.add_parser("serve", help="open the rig behind a Ray actor until Ctrl-C (torque off at exit); sessions find it by name")
    s.add_argument("--config", type=Path, default=None, help="the rig's config (TOML, docs/config.md): its port, calibration, joint map, [safety]")
    s.add_argument("--name", default=None, help="the rig's name in sessions (default the config file's name)")
    s.add_argument("--ray", default=None, metavar="ADDRESS", help="the cluster's head (default: the cluster `ray start` started on this computer)")
    s.add_argument("--port", default=None, help="servo bus port (overrides [rig].port)")
    s.add_argument("--dry-run", action="store_true", help="serve a virtual rig on simulated time instead (rehearsal; --reality for its physics)")
    s.add_argument("--morphology", choices=["static", "active", "nofoot"], default=None, help="with --dry-run: the virtual rig's robot")
    add_reality_flag(s)
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.fleet import serve, served_spec

    spec = served_spec(args.config, args.name, args.port, args.dry_run, args.morphology, args.reality)

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        return serve(spec, args.ray)
    finally:
        signal.signal(signal.SIGTERM, previous)
