"""``hilgait demo``: a short twin evolution of the active morphology (the main job, on the twin)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from hilgait.trials.session import SessionSettings

DEMO = SessionSettings(morphology="active", optimizer="ga", pop=24, gens=8, mutation=0.5, seed=1)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="evolve the active morphology on the twin for a minute or two (GA, pop 24, 8 generations)")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    p.add_argument("--out", type=Path, default=None, help="session folder (default logs/<time>-demo-active-ga-s1)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.commands.evolve import evolve

    folder = args.out or Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-demo-active-ga-s1"
    print(f"hilgait demo: the paper's GA on the PyBullet twin, active morphology, pop {DEMO.pop} x {DEMO.gens} generations, {args.workers} workers")
    journal, _, files = evolve(folder, DEMO, workers=args.workers)
    gens = journal.generations()
    best = journal.best()
    print(f"generation 1 mean {gens[0]['mean']:.2f}, best {gens[0]['best']:.2f}; generation {len(gens)} mean {gens[-1]['mean']:.2f}, best {gens[-1]['best']:.2f}")
    print(f"best gait: fitness {best['fitness']:.2f}, {best['distance']:.2f} m at {best['speed']:.3f} m/s")
    print(f"log: {folder}  (evaluations.csv, generations.csv, best.json, journal.sqlite)")
    print(f"plot: {files['fitness.png']}")
    print(f"replay the best gait: hilgait play --morphology active --genome {','.join(f'{g:.4f}' for g in best['genome'])}")
    return 0
