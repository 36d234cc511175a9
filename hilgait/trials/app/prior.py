"""The twin as a prior for Bayesian optimization on the rig (``--prior twin``): a candidate set the twin walks before the session.

As in Intelligent Trial and Error, the twin's fitness over a space-filling set
of genomes (a seeded Latin hypercube, plus the warm start's genomes) is the
GP's prior mean; the session only looks the set up, it never waits on the
twin. The set is deterministic for the session's seed and stored in the
journal, so resume is exact. With an ensemble twin every member walks the set:
the prior is the members' mean fitness, and their std its uncertainty
(``Prior.std``, which bo adds to the GP's kernel: where the twins disagree the
rig's trials decide).
"""

from __future__ import annotations

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import Prior
from hilgait.optimizer.design import latin_hypercube
from hilgait.sim_twin.physics import describe_physics, physics_from_setting
from hilgait.trials.evaluation.twin import make_evaluator
from hilgait.trials.session.settings import SessionSettings

PRIOR_STREAM = 0x9121  # the candidate set's random stream, apart from the optimizer's (seed, PRIOR_STREAM)


def twin_prior(settings: SessionSettings, workers: int | None = None, ray: str | None = None, show: bool = True) -> Prior:
    """Walk ``prior_candidates`` genomes (and the seed genomes) on the session's twin (its ``twin_physics``) with the
    session's trial settings; their fitness is the prior."""
    morph = morphology(settings.morphology)
    rng = np.random.default_rng([settings.seed, PRIOR_STREAM])
    design = latin_hypercube(settings.prior_candidates, genome_length(morph), rng)
    genomes = np.vstack([np.array(settings.seed_genomes, dtype=float).reshape(-1, design.shape[1]), design])
    physics = physics_from_setting(settings.twin_physics)
    evaluator = make_evaluator(morph.name, settings.trial_config(), workers, ray, physics)
    members = len(physics.members())
    fitness = np.full((len(genomes), members), np.nan)
    columns = (TextColumn("twin prior"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    try:
        with Progress(*columns, disable=not show, transient=True) as progress:
            task = progress.add_task("", total=len(genomes))
            for k, outcome in enumerate(evaluator.evaluate(list(genomes))):
                if outcome.result is not None:
                    fitness[k] = (outcome.extra or {}).get("ensemble_fitness", outcome.result.fitness)
                progress.advance(task)
    finally:
        evaluator.close()
    worst = float(np.nanmin(fitness)) if np.isfinite(fitness).any() else 0.0
    fitness = np.where(np.isfinite(fitness), fitness, worst)
    physics_text = "default physics" if not settings.twin_physics else describe_physics(physics)
    source = f"twin, {morph.name}, {physics_text}, {len(genomes)} candidates"
    if members == 1:
        return Prior(genomes, fitness[:, 0], source=source)
    return Prior(genomes, fitness.mean(axis=1), source=source, std=fitness.std(axis=1))
