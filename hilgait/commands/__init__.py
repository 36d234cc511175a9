"""One module per ``hilgait`` subcommand, each with ``register(subparsers)``: it parses arguments and calls one function.

Commands import the library lazily (inside ``run``), so ``hilgait --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hilgait.errors import UserError

# flag -> SessionSettings field, for the commands that start a session
SETTING_FLAGS = {
    "morphology": "morphology", "optimizer": "optimizer", "pop": "pop", "gens": "gens", "mutation": "mutation", "seed": "seed",
    "sigma0": "sigma0", "periods": "periods", "warmup": "warmup_periods", "seed_from": "seed_from", "rewalk": "rewalk",
    "budget": "budget", "initial": "initial", "prior": "prior", "prior_candidates": "prior_candidates",
}


def add_backend_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 1 = serial)")
    p.add_argument(
        "--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help="evaluate on Ray: a cluster ADDRESS, or a local Ray when no address is given",
    )


def add_bo_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--budget", type=int, default=None, metavar="TRIALS", help="bo: trials in all (default pop x gens)")
    p.add_argument("--initial", type=int, default=None, metavar="N", help="bo: the initial design's size (default: 2 x genes, or one batch with a prior)")
    p.add_argument(
        "--prior", choices=["none", "twin"], default=None, help="bo: twin = the GP models the robot's residual from the twin's prediction (default none)",
    )
    p.add_argument("--prior-candidates", type=int, default=None, metavar="M", help="bo --prior twin: genomes the twin walks before the session (default 2000)")


def add_twin_flag(p: argparse.ArgumentParser, what: str = "the twin's physics") -> None:
    p.add_argument(
        "--twin", type=Path, default=None, metavar="FILE",
        help=f"{what}: a twin physics TOML (docs/twin.md, e.g. from `hilgait twin fit`); default the default twin",
    )


def add_reality_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--reality", type=Path, default=None, metavar="FILE",
        help="the virtual rig's own physics (docs/twin.md; e.g. examples/reality/soft.toml): a robot that differs from the twin; default the twin's",
    )


def add_rewalk_flag(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--rewalk", type=int, default=None, metavar="K", help=f"at the end, walk the top 3 candidates K more times each (0 = none; default {default})",
    )


def given_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The session settings given as flags (a flag not given is absent: it never overwrites a config or a default)."""
    given = {field: getattr(args, flag) for flag, field in SETTING_FLAGS.items() if getattr(args, flag, None) is not None}
    if "seed_from" in given:
        given["seed_from"] = str(given["seed_from"])
    return given


def check_workers(workers: int | None) -> None:
    """Refuse ``--workers`` < 1 before anything is written (a session folder made for nothing would block the next run's --out)."""
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}", "give 1 for serial, or leave it out for all cores")


def check_baud(baud: int) -> None:
    """Refuse a ``--baud`` the AX-18 cannot run at, listing the ones it can, before any port is opened."""
    from hilgait.robot import ax18

    if baud not in ax18.BAUD_REGISTER:
        raise UserError(f"baud {baud} is not an AX-18 rate: choose one of {', '.join(map(str, ax18.BAUD_REGISTER))}")
