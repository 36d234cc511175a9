"""``hilgait demo``: the main job on its embedded default, the twin."""

from __future__ import annotations

import argparse

from hilgait.commands.play import format_result
from hilgait.gait.genome import default_genome
from hilgait.morphology import MORPHOLOGIES, morphology


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="walk the default gait of every morphology on the twin")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.sim_twin.evaluate import TwinEvaluator

    print("hilgait demo: the default gait of each morphology, 12 scored periods on the PyBullet twin")
    for name in MORPHOLOGIES:
        evaluator = TwinEvaluator(name)
        try:
            print(format_result(name, evaluator(default_genome(morphology(name)))))
        finally:
            evaluator.close()
    return 0
