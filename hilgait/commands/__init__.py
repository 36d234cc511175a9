"""One module per ``hilgait`` subcommand, each with ``register(subparsers)``: it parses arguments and calls one function.

Commands import the library lazily (inside ``run``), so ``hilgait --help`` stays fast.
"""

from __future__ import annotations

import argparse
from typing import Any

# flag -> SessionSettings field, for the commands that start a session
SETTING_FLAGS = {
    "morphology": "morphology", "optimizer": "optimizer", "pop": "pop", "gens": "gens", "mutation": "mutation", "seed": "seed",
    "sigma0": "sigma0", "periods": "periods", "warmup": "warmup_periods", "seed_from": "seed_from",
}


def add_backend_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 1 = serial)")
    p.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help="evaluate on Ray: a cluster ADDRESS, or a local Ray when no address is given")


def given_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The session settings given as flags (a flag not given is absent: it never overwrites a config or a default)."""
    given = {field: getattr(args, flag) for flag, field in SETTING_FLAGS.items() if getattr(args, flag, None) is not None}
    if "seed_from" in given:
        given["seed_from"] = str(given["seed_from"])
    return given
