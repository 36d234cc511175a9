"""The evolution loop: an optimizer, an ``Evaluator`` and a ``Journal``, resumable trial by trial.

``run_session`` asks the optimizer for a generation, evaluates the slots not
yet journaled (each trial is committed as it finishes), re-runs invalid
trials up to ``max_attempts`` times, tells the optimizer and stores its state
with the generation's statistics. Resume (``--resume DIR``) is the same call
on an existing journal: restore the last state, ask() again (the same
genomes), reuse the journaled trials, evaluate only what is missing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.gait.controller import GaitTiming
from hilgait.gait.genome import genes, genome_length
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.optimizer import OPTIMIZERS, Optimizer, make_optimizer, restore
from hilgait.trials.journal import Journal, JournalError
from hilgait.trials.parallel import Evaluator, Outcome
from hilgait.trials.trial import TrialConfig


class TrialError(Exception):
    """A trial stayed invalid after every allowed attempt."""


@dataclass(frozen=True)
class SessionSettings:
    """Everything that decides a session's results (stored in the journal as JSON)."""

    morphology: str = "active"
    optimizer: str = "ga"
    pop: int = 256
    gens: int = 50
    mutation: float = 0.5  # GA mutation probability p (Table 2: 0.3, 0.5, 0.7)
    seed: int = 1
    sigma0: float = 0.25  # CMA-ES initial step size, in genome units
    robot: str = "twin"
    periods: int = 12
    warmup_periods: int = 2
    tick_hz: float = 100.0
    gait_period: float = 1.0  # s
    duty: float = 0.6
    # Warm start: genomes that replace the first slots of generation 0 (from a twin session's best).
    # Stored in the settings, so a resumed session never depends on the folder they came from.
    seed_genomes: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed_genomes", tuple(tuple(float(x) for x in g) for g in self.seed_genomes))
        n = genome_length(morphology(self.morphology)) if self.morphology in MORPHOLOGIES else 0
        if any(len(g) != n for g in self.seed_genomes) or len(self.seed_genomes) > self.pop:
            raise ValueError(f"seed genomes must be at most pop = {self.pop} genomes of {n} genes for {self.morphology}")
        self.new_optimizer()  # refuse an impossible budget (e.g. a GA population < 4) before any folder exists
        if self.morphology not in MORPHOLOGIES:
            raise ValueError(f"unknown morphology {self.morphology!r}: choose one of {', '.join(MORPHOLOGIES)}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"unknown optimizer {self.optimizer!r}: choose one of {', '.join(OPTIMIZERS)}")
        if self.pop < 1 or self.gens < 1:
            raise ValueError(f"--pop and --gens must be >= 1, got {self.pop} and {self.gens}")
        self.trial_config()

    def trial_config(self) -> TrialConfig:
        return TrialConfig(periods=self.periods, warmup_periods=self.warmup_periods, tick_hz=self.tick_hz, timing=GaitTiming(self.gait_period, self.duty))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SessionSettings:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise JournalError(f"session settings have unknown keys {sorted(unknown)}: written by a newer hilgait?")
        return cls(**d)

    def new_optimizer(self) -> Optimizer:
        dim = genome_length(morphology(self.morphology))
        return make_optimizer(self.optimizer, dim, self.seed, self.pop, self.gens, mutation=self.mutation, sigma0=self.sigma0)


TrialCallback = Callable[[int, int, Outcome], None]  # (generation, slot, outcome)
GenerationCallback = Callable[[int, dict[str, float]], None]  # (generation, statistics)


def open_optimizer(journal: Journal) -> Optimizer:
    """The optimizer at the journal's last stored state (or a fresh one, stored as state 0)."""
    last = journal.last_state()
    if last is None:
        opt = SessionSettings.from_dict(journal.settings()).new_optimizer()
        journal.save_state(0, opt.state())
        return opt
    generation, state = last
    opt = restore(state)
    if opt.generation != generation:
        raise JournalError(f"journal state {generation} holds an optimizer at generation {opt.generation}")
    return opt


def run_session(
    journal: Journal,
    evaluator: Evaluator,
    on_trial: TrialCallback | None = None,
    on_generation: GenerationCallback | None = None,
    max_attempts: int = 3,
) -> Optimizer:
    """Evolve until the optimizer stops, journaling every trial; safe to call again after a crash."""
    opt = open_optimizer(journal)
    seeds = np.array(SessionSettings.from_dict(journal.settings()).seed_genomes, dtype=float)
    while not opt.stop():
        g = opt.generation
        genomes = opt.ask()
        if g == 0 and len(seeds):
            genomes = genomes.copy()
            genomes[: len(seeds)] = seeds  # deterministic: the same on every resume
        done = journal.valid_trials(g)
        for slot, (genome, _) in done.items():
            if slot >= len(genomes) or not np.array_equal(genome, genomes[slot]):
                raise JournalError(f"journaled trial (generation {g}, slot {slot}) is not the genome the restored optimizer asks for")
        results = {slot: r for slot, (_, r) in done.items()}
        for attempt in range(max_attempts):
            missing = [s for s in range(len(genomes)) if s not in results]
            if not missing:
                break
            for slot, outcome in zip(missing, evaluator.evaluate([genomes[s] for s in missing])):
                journal.add_trial(g, slot, genomes[slot], outcome.result, outcome.valid, outcome.reason, outcome.extra)
                if outcome.valid and outcome.result is not None:
                    results[slot] = outcome.result
                if on_trial is not None:
                    on_trial(g, slot, outcome)
        missing = [s for s in range(len(genomes)) if s not in results]
        if missing:
            raise TrialError(f"generation {g}: slots {missing} still invalid after {max_attempts} attempts; fix the cause and --resume")
        fitness = np.array([results[s].fitness for s in range(len(genomes))], dtype=float)
        opt.tell(genomes, fitness)
        stats = journal.finish_generation(g, fitness, opt.state())
        if on_generation is not None:
            on_generation(g, stats)
    return opt


def export_session(journal: Journal) -> dict[str, Path]:
    """The human-readable files and the Fig. 5-like plot (fitness.png) of a session."""
    from hilgait.trials.plots import fitness_plot

    settings = SessionSettings.from_dict(journal.settings())
    out = journal.export(tuple(g.name for g in genes(morphology(settings.morphology))))
    title = f"{settings.morphology}, {settings.optimizer}, pop {settings.pop}, seed {settings.seed}"
    out["fitness.png"] = fitness_plot(journal.generations(), journal.folder / "fitness.png", title)
    return out
