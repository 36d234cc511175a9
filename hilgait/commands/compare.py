"""``hilgait compare SESSION...``: sessions side by side (Tables 3 and 4 of the paper), with bootstrap intervals and a rank test."""

from __future__ import annotations

import argparse
from pathlib import Path

GROUP_KEYS = ("morphology", "optimizer", "seed", "twin")  # as hilgait.trials.app.compare.GROUP_KEYS (not imported: --help stays fast)
BY_RIG = "rig"  # as hilgait.trials.app.compare.run.BY_RIG


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare sessions (rig, dry run, twin, study folders) by morphology: speeds, confidence intervals, a rank test, plots")
    p.add_argument("sessions", type=Path, nargs="+", metavar="SESSION", help="session folders, or study folders (their <morphology>/<run>/ sessions)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default ./compare-<time>)")
    p.add_argument(
        "--by",
        choices=(*GROUP_KEYS, BY_RIG),
        default="morphology",
        help="group sessions by morphology (default), optimizer, seed, or twin (what walked the trials: twin, dry run, rig); "
        "rig: each session's rigs side by side (sessions over several rigs)",
    )
    p.add_argument(
        "--allow-mixed", action="store_true",
        help="compare sessions that differ in more than --by (trial settings; morphology, optimizer or robot but for the one compared)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.compare import run_compare

    return run_compare(args.sessions, args.out, args.by, args.allow_mixed)
