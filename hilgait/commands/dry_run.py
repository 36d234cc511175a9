"""``hilgait dry-run``: a short on-robot session through the whole hardware path, against the twin.

The real dynamixel-sdk driver talks to the virtual AX-18 bus, the real encoder
reader to the virtual encoder, the real ArUco tracker to synthetic frames, the
real Kalman filter fuses them, and the real asyncio runner drives it all, in
real time. Faults can be injected (``--faults``).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict
from pathlib import Path

from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dry-run", help="a short session through the real driver, reader, tracker, filter and runner, against the twin")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active")
    p.add_argument("--optimizer", choices=["ga", "cmaes", "random"], default="ga")
    p.add_argument("--pop", type=int, default=6, help="trials per generation (default 6)")
    p.add_argument("--gens", type=int, default=2, help="generations (default 2)")
    p.add_argument("--periods", type=int, default=4, help="scored periods per trial (default 4; the rig's default is 12)")
    p.add_argument("--warmup", type=int, default=1, help="warm-up periods (default 1)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--config", type=Path, default=None, help="take [safety] and [session] from this config (flags above win)")
    p.add_argument("--faults", default="", help="e.g. drop=0.01,corrupt=0.01,heat=2:66,silent=20:2,encoder_dropout=5:0.3,lost_frames=0.05")
    p.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-dryrun-<morphology>)")
    p.add_argument("--no-live", action="store_true", help="plain output instead of the live operator view")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.commands.evolve import finish_on_robot
    from hilgait.trials.config import load_config, parse_config
    from hilgait.trials.onrobot import config_to_dict, start_session
    from hilgait.trials.rigs import open_dry_run, parse_dry_run_faults

    faults = parse_dry_run_faults(args.faults)
    base = config_to_dict(load_config(args.config)) if args.config else {"rig": {}, "safety": {}, "session": {}}
    base["rig"].update(robot="dynamixel", morphology=args.morphology, port="virtual")
    base["session"].update(optimizer=args.optimizer, pop=args.pop, gens=args.gens, periods=args.periods, warmup_periods=args.warmup, seed=args.seed)
    cfg = parse_config(base, "dry-run")
    folder = args.out or Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-dryrun-{args.morphology}"
    journal = start_session(folder, cfg, dry_run=asdict(faults))
    print(f"dry run: {args.morphology}, {args.optimizer} pop {args.pop} x {args.gens}, {args.periods} scored periods a trial, faults: {args.faults or 'none'}")
    return finish_on_robot(journal, cfg, folder, lambda c: open_dry_run(c.rig.morphology, faults, c.safety), live=not args.no_live)
