"""``hilgait bench twin``: measured speed of the twin (numbers go to docs/benchmarks.md)."""

from __future__ import annotations

import argparse

from hilgait.commands import add_twin_flag


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure the twin's speed (prints numbers; asserts nothing)")
    p.add_argument("area", choices=["twin"], help="what to measure")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats; the best is reported (default 5)")
    add_twin_flag(p, "the twin to measure")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.bench import bench_twin

    return bench_twin(args.twin, args.repeats)
