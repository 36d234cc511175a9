"""``hilgait play``: walk one gait on the twin and print its result."""

from __future__ import annotations

import argparse

from hilgait.gait.genome import default_genome, parse_genome
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.trials.trial import TrialConfig, TrialResult


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("play", help="walk one gait and print distance, speed and fitness")
    p.add_argument("--robot", choices=["twin"], default="twin", help="where to walk (default: the PyBullet twin)")
    p.add_argument("--morphology", choices=MORPHOLOGIES, default="active")
    p.add_argument("--genome", help="comma-separated genes in [0, 1] (default: a hand-made gait)")
    p.add_argument("--periods", type=int, default=12, help="scored gait periods (default 12)")
    p.add_argument("--warmup", type=int, default=2, help="unscored warm-up periods (default 2)")
    p.add_argument("--gui", action="store_true", help="open PyBullet's window to watch the twin")
    p.set_defaults(func=run)


def format_result(name: str, r: TrialResult) -> str:
    return (
        f"{name:7s} distance {r.distance:7.3f} m   speed {r.speed:6.3f} m/s   fitness {r.fitness:8.2f}"
        f"   joint travel {r.joint_travel:6.1f} rad   clamped {r.clamped}"
    )


def run(args: argparse.Namespace) -> int:
    from hilgait.sim_twin.evaluate import TwinEvaluator

    morph = morphology(args.morphology)
    genome = parse_genome(args.genome, morph) if args.genome else default_genome(morph)
    evaluator = TwinEvaluator(morph.name, TrialConfig(periods=args.periods, warmup_periods=args.warmup), gui=args.gui)
    try:
        print(format_result(morph.name, evaluator(genome)))
    finally:
        evaluator.close()
    return 0
