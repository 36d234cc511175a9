"""``hilgait report DIR``: plots and a summary of a session (twin or robot), from its journal."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="plot a session: fitness per generation, speed per trial, temperatures, best gait")
    p.add_argument("folder", type=Path, help="a session folder (logs/...)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.report import report

    return report(args.folder)
