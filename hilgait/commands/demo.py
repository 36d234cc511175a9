"""``hilgait demo``: a short twin evolution of the active morphology (the main job, on the twin)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hilgait.commands import add_twin_flag


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="evolve the active morphology on the twin for a minute or two (GA, pop 24, 8 generations)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 1 = serial)")
    p.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-demo-active-ga-s1)")
    add_twin_flag(p, "the twin to evolve on")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.commands import check_workers
    from hilgait.trials.app.demo import demo

    check_workers(args.workers)
    return demo(args.out, args.workers, args.twin)
