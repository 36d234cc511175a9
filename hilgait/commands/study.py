"""``hilgait study``: the paper's simulation experiment on the twin (Sec. 4.1, Table 3, Fig. 5).

3 morphologies x 9 runs (mutation p in {0.3, 0.5, 0.7} x 3 seeds) of the GA,
each a resumable session in ``<out>/<morphology>/p<p>-s<seed>``. The table
pools the individuals of every run's final generation (the paper's "mean and
standard deviation of the individuals in generation 50"), per morphology;
the plot pools each generation's individuals over the 9 runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hilgait.commands import add_backend_flags, check_workers

STUDY_MORPHOLOGIES = ("active", "static", "nofoot")  # Table 3's column order


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="the paper's experiment on the twin: 3 morphologies x 9 GA runs, Table 3 and Fig. 5")
    p.add_argument("--pop", type=int, default=256, help="population (default 256, the paper's)")
    p.add_argument("--gens", type=int, default=50, help="generations (default 50, the paper's)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="seeds per mutation probability (default 1 2 3)")
    p.add_argument(
        "--morphologies", nargs="+", default=list(STUDY_MORPHOLOGIES), choices=STUDY_MORPHOLOGIES,
        help=f"the morphologies to compare (default all: {' '.join(STUDY_MORPHOLOGIES)})",
    )
    p.add_argument("--out", type=Path, default=None, help="study folder (default logs/<time>-study); run again to resume")
    add_backend_flags(p)
    p.add_argument(
        "--twin", nargs="+", default=None, metavar="[MORPH=]FILE",
        help="the twin (or ensemble) the runs evolve on: one FILE for all, or MORPH=FILE for each morphology (a fit sees one); "
        "default the default twin; a study folder run on another twin is refused",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.trials.app.study import run_study

    check_workers(args.workers)
    return run_study(args.out, args.morphologies, args.seeds, args.pop, args.gens, args.workers, args.ray, args.twin)
