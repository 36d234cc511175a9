"""One module per ``hilgait`` subcommand, each with ``register(subparsers)``: it parses arguments and calls one function.

Commands import the library lazily (inside ``run``), so ``hilgait --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from hilgait.errors import UserError

# flag (argparse dest) -> SessionSettings field, for the commands that start a session
SETTING_FLAGS = {
    "morphology": "morphology", "optimizer": "optimizer", "pop": "pop", "gens": "gens", "mutation": "mutation", "seed": "seed",
    "sigma0": "sigma0", "periods": "periods", "warmup_periods": "warmup_periods", "seed_from": "seed_from", "rewalk": "rewalk",
    "budget": "budget", "initial": "initial", "prior": "prior", "prior_candidates": "prior_candidates",
}


def add_session_flags(p: argparse.ArgumentParser, defaults: dict[str, str]) -> None:
    """The session settings as flags, declared once for every command that starts a session; ``defaults``: what that
    command does when a flag is left out (shown in its help), one entry per flag it takes (the others are not added)."""
    from hilgait.morphology import MORPHOLOGIES
    from hilgait.optimizer import OPTIMIZERS

    def flag(name: str, *aliases: str, **kw: Any) -> None:
        dest = name.replace("-", "_")
        if dest in defaults:
            kw["help"] = f"{kw['help']} (default {defaults[dest]})"
            p.add_argument(f"--{name}", *aliases, dest=dest, default=None, **kw)

    flag("morphology", choices=MORPHOLOGIES, help="the robot's feet: static, active (ankle driven) or nofoot")
    flag("optimizer", choices=OPTIMIZERS, help="ga (the paper's), cmaes, random, bo (Bayesian optimization), optuna-tpe or optuna-cmaes")
    flag("pop", type=int, help="trials per generation (bo: per batch)")
    flag("gens", type=int, help="generations")
    flag("mutation", type=float, help="GA mutation probability per gene (the paper tried 0.3, 0.5, 0.7)")
    flag("seed", type=int, help="random seed")
    flag("sigma0", type=float, help="CMA-ES initial step size, in genome units (genes are 0..1)")
    flag("periods", type=int, help="scored gait periods per trial")
    flag("warmup-periods", "--warmup", type=int, help="unscored warm-up periods per trial, before the scored ones")
    flag("seed-from", type=Path, metavar="DIR", help="warm start: the best genomes of an earlier session (usually the twin's) are walked first")
    flag("rewalk", type=int, metavar="K", help="at the end, walk each of the top candidates K more times, so the best is a mean, not a lucky walk")
    flag("budget", type=int, metavar="TRIALS", help="bo: trials in all")
    flag("initial", type=int, metavar="N", help="bo: the first N trials spread over the genome space before the model picks")
    flag("prior", choices=["none", "twin"], help="bo: twin = start from the twin's predicted fitness and learn how far the robot differs")
    flag("prior-candidates", type=int, metavar="M", help="bo --prior twin: gaits the twin walks before the session, to predict from")


SESSION_DEFAULTS = {  # the defaults the session settings have (a rig config's or a command's own may differ)
    "morphology": "active", "optimizer": "ga", "mutation": "0.5", "seed": "1", "sigma0": "0.25",
    "budget": "pop x gens", "initial": "2 x the genes, or one batch with a prior", "prior": "none", "prior_candidates": "2000",
}


def add_backend_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 1 = serial)")
    p.add_argument(
        "--ray", nargs="?", const="local", default=None, metavar="ADDRESS", help="evaluate on Ray: a cluster ADDRESS, or a local Ray when no address is given",
    )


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
