"""``hilgait bench twin``: measured speed of the twin (numbers go to docs/benchmarks.md)."""

from __future__ import annotations

import argparse

from hilgait.commands import add_twin_flag
from hilgait.morphology import MORPHOLOGIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure the twin's speed (prints numbers; asserts nothing)")
    p.add_argument("area", choices=["twin"], help="what to measure")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats; the best is reported (default 5)")
    add_twin_flag(p, "the twin to measure")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.errors import UserError
    from hilgait.sim_twin.bench import measure
    from hilgait.sim_twin.physics import TwinPhysics, describe_physics
    from hilgait.trials.app.physics_files import read_physics

    if args.repeats < 1:
        raise UserError(f"--repeats must be >= 1, got {args.repeats}")
    physics = read_physics(args.twin, "--twin") if args.twin is not None else TwinPhysics()
    print(f"twin speed, one core, 14 s simulated per evaluation (2 warm-up + 12 scored periods); {describe_physics(physics)}")
    print(f"{'morphology':10s} {'evals/s':>8s} {'x real time':>12s} {'physics share':>14s} {'loop steps/s':>13s} {'raw steps/s':>12s}")
    for name in MORPHOLOGIES:
        s = measure(name, repeats=args.repeats, physics=physics)
        print(
            f"{s.morphology:10s} {s.evals_per_s:8.2f} {s.real_time_factor:12.1f} {s.physics_share:14.3f}"
            f" {s.loop_steps_per_s:13.0f} {s.raw_steps_per_s:12.0f}"
        )
    return 0
