"""The ``hilgait`` console script.

Each subcommand lives in its own module in ``hilgait.commands`` with a
``register(subparsers)`` function that adds its parser and sets ``func``;
this file only discovers and dispatches them. A ``UserError`` (hilgait.errors)
is printed as one line with its hint (exit 2); any other exception is a bug
and shows its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import hilgait.commands
from hilgait.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hilgait", description="Evolve biped gaits on the hub rig or its PyBullet twin.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(hilgait.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"hilgait.commands.{info.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    name = command_name(args)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:  # anything else is a bug: its traceback shows
        print(f"hilgait {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hilgait {name}: interrupted", file=sys.stderr)
        return 130


def command_name(args: argparse.Namespace) -> str:
    """The command as typed, with its action for commands that have them ('twin fit', 'calibrate hub', 'synth video')."""
    action = next((v for k, v in vars(args).items() if (k.endswith("_command") or k in ("what", "area")) and isinstance(v, str)), None)
    return args.command if action is None else f"{args.command} {action}"


if __name__ == "__main__":
    sys.exit(main())
