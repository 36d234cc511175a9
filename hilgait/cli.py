"""The ``hilgait`` console script.

Each subcommand lives in its own module in ``hilgait.commands`` with a
``register(subparsers)`` function that adds its parser and sets ``func``;
this file only discovers and dispatches them.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import hilgait.commands


class UserError(Exception):
    """A problem the user can fix: printed as one clear line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hilgait", description="Evolve biped gaits on the hub rig or its PyBullet twin.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(hilgait.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"hilgait.commands.{info.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, FileNotFoundError) as exc:
        print(f"hilgait {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hilgait {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
