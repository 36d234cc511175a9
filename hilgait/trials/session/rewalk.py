"""The final re-walk phase: the session's top candidates walked again, so the reported best is the best mean, not the luckiest walk.

A real robot walks the same gait differently each time (QuadraTot's champion,
re-walked 11 times: 26 +/- 13 body lengths a minute), so the single best trial
of a session is biased upward. After the optimizer stops, the ``rewalk_top``
genomes with the best estimated mean are each walked ``rewalk`` more times,
journaled as checks of kind ``rewalk`` (after the optimizer's last tell: it never sees them). The
estimate is a bo session's GP posterior mean at the walked genomes (it pools
the neighbours' walks and knows the noise), else the mean fitness over each
genome's walks so far. The candidates are fixed when the phase starts (stored
in the journal's meta), so a resumed phase walks the same genomes.

``session_best`` is the one rule for "the session's best", the gait to walk
next, wherever a person reads it (summaries, ``report``, ``best.json``, the
live view): a bo session's best GP posterior mean; for the others the
candidate with the best re-walked mean once the re-walk phase has run, else
the best single trial (the only estimate a GA or CMA-ES run has of a walked
gait). Its evidence is every valid walk of that genome.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilgait.optimizer import BayesOpt, Optimizer
from hilgait.trial.outcome import Evaluator, Outcome
from hilgait.trials.session.journal import Journal

REWALK = "rewalk"
CANDIDATES = "rewalk_candidates"  # journal meta key


def walks_by_genome(journal: Journal) -> dict[tuple[float, ...], list[dict[str, float]]]:
    """Every valid walk of each genome: its population trials (not the failed ones), elite re-walks and final re-walks."""
    walks: dict[tuple[float, ...], list[dict[str, float]]] = {}
    for _, _, genome, result, failed in journal.trial_results(with_failed=True):
        if result is not None and not failed:
            walks.setdefault(tuple(genome), []).append({"fitness": result.fitness, "speed": result.speed, "distance": result.distance})
    for check in journal.checks():
        if check["valid"] and check["kind"] in ("elite", REWALK):
            walks.setdefault(tuple(check["genome"]), []).append({k: check[k] for k in ("fitness", "speed", "distance")})
    return walks


@dataclass(frozen=True)
class SessionBest:
    """The session's best gait by ``session_best``'s rule, with the evidence for it."""

    genome: tuple[float, ...]
    rule: str  # how it was chosen: "GP posterior mean", "best re-walked mean" or "best single trial"
    expected_fitness: float  # what another walk should score by that rule
    fitness: tuple[float, ...]  # every valid walk of the genome (population trials, elite checks, re-walks)
    speed: tuple[float, ...]  # m/s, the same walks

    def evidence(self) -> str:
        """'3 walks: 0.554 +/- 0.012 m/s, fitness 135.1 +/- 2.0' (no spread for one walk)."""
        n = len(self.speed)
        if n == 0:
            return "not walked"
        if n == 1:
            return f"1 walk: {self.speed[0]:.3f} m/s"
        v, f = np.array(self.speed), np.array(self.fitness)
        return f"{n} walks: {v.mean():.3f} +/- {v.std(ddof=1):.3f} m/s, fitness {f.mean():.2f} +/- {f.std(ddof=1):.2f}"

    def play_line(self, morphology: str) -> str:
        return f"hilgait play --morphology {morphology} --genome {','.join(f'{g:.4f}' for g in self.genome)}"

    def to_json(self) -> dict[str, Any]:
        """best.json's fields: ``fitness`` is what another walk should score, the walks it rests on beside it."""
        return {
            "genome": list(self.genome), "rule": self.rule, "fitness": self.expected_fitness, "walks": len(self.speed),
            "walk_fitness": list(self.fitness), "walk_speed": list(self.speed),
        }


def session_best(journal: Journal, opt: Optimizer | None) -> SessionBest | None:
    """The session's best by the one rule (module docstring); None before any valid trial."""
    walks = walks_by_genome(journal)
    top = model_best(opt)
    if top is not None:
        genome, rule, expected = top.genome, "GP posterior mean", top.mean
    else:
        rewalked = [c for c in rewalk_summary(journal) if c["walks"]]
        single = journal.best()
        if rewalked:
            genome, rule, expected = tuple(float(x) for x in rewalked[0]["genome"]), "best re-walked mean", rewalked[0]["fitness_mean"]
        elif single is not None:
            genome, rule, expected = tuple(float(x) for x in single["genome"]), "best single trial", single["fitness"]
        else:
            return None
    mine = walks.get(genome, [])
    return SessionBest(genome, rule, float(expected), tuple(w["fitness"] for w in mine), tuple(w["speed"] for w in mine))


@dataclass(frozen=True)
class ModelBest:
    """A bo session's best gait by the model: the observed genome with the best GP posterior mean."""

    genome: tuple[float, ...]
    mean: float  # the posterior mean there (fitness units): the fitness expected of another walk
    noise_std: float  # the learned trial-to-trial noise (fitness units)


def fitted_bo(opt: Optimizer | None) -> BayesOpt | None:
    """``opt`` if it is a bo optimizer with a posterior (a feasible trial told), else None."""
    return opt if isinstance(opt, BayesOpt) and opt.noise_std is not None else None


def model_best(opt: Optimizer | None) -> ModelBest | None:
    """A bo optimizer's posterior-mean best; None for the other optimizers and before a feasible trial."""
    bo = fitted_bo(opt)
    if bo is None or bo.noise_std is None:
        return None
    genome, mean = bo.best()
    return ModelBest(tuple(float(x) for x in genome), mean, bo.noise_std)


def candidates(journal: Journal, top: int, opt: Optimizer | None = None) -> list[tuple[float, ...]]:
    """The ``top`` walked genomes by estimated mean (ties: the first walked).

    The estimate: ``opt``'s posterior mean when it is a bo optimizer (the session's last state), else
    the mean fitness over each genome's walks.
    """
    walks = walks_by_genome(journal)
    genomes = list(walks)
    bo = fitted_bo(opt)
    if bo is not None and genomes:
        score = [float(m) for m in bo.predict(np.array(genomes, dtype=float))[0]]
    else:
        score = [float(np.mean([w["fitness"] for w in walks[g]])) for g in genomes]
    order = sorted(range(len(genomes)), key=lambda i: -score[i])
    return [genomes[i] for i in order[:top]]


def rewalk_phase(
    journal: Journal, evaluator: Evaluator, opt: Optimizer | None = None, on_walk: Callable[[int, Outcome], None] | None = None,
) -> list[dict[str, Any]]:
    """Walk each candidate until it has ``rewalk`` valid re-walks (each invalid walk re-run up to ``max_attempts`` times); return the summary.

    ``opt``: the session's optimizer after its last tell (a bo one ranks the candidates by its posterior mean).
    """
    s = journal.settings
    if s.rewalk == 0:
        return []
    chosen = journal.meta(CANDIDATES)
    if chosen is None:  # fixed once, before the first re-walk: a resumed phase walks the same genomes
        chosen = [list(g) for g in candidates(journal, s.rewalk_top, opt)]
        journal.put_meta(CANDIDATES, chosen)
    if getattr(evaluator, "walks_in_parallel", False):  # several rigs: every walk in one batch, spread over the rigs
        _rewalk_batched(journal, evaluator, chosen, on_walk)
        return rewalk_summary(journal)
    for k, genome in enumerate(chosen):
        failures = 0
        while len(_rewalks(journal, genome)) < s.rewalk and failures < s.max_attempts:
            outcome = next(iter(evaluator.evaluate([np.array(genome, dtype=float)])))
            journal.add_check(s.gens, REWALK, np.array(genome, dtype=float), outcome)
            failures += 0 if outcome.valid else int(outcome.invalid is not None and outcome.invalid.counts_as_attempt)
            if on_walk is not None:
                on_walk(k, outcome)
    return rewalk_summary(journal)


def _rewalk_batched(journal: Journal, evaluator: Evaluator, chosen: list[list[float]], on_walk: Callable[[int, Outcome], None] | None) -> None:
    """The re-walks still missing, candidate-interleaved, handed to the evaluator at once (a fleet spreads each candidate's
    walks over its rigs); invalid walks re-run in the next round, each candidate at most ``max_attempts`` failures."""
    s = journal.settings
    failures = [0] * len(chosen)
    while True:
        need = [max(0, s.rewalk - len(_rewalks(journal, g))) if failures[k] < s.max_attempts else 0 for k, g in enumerate(chosen)]
        order = [k for j in range(max(need, default=0)) for k in range(len(chosen)) if need[k] > j]
        if not order:
            return
        for k, outcome in zip(order, evaluator.evaluate([np.array(chosen[k], dtype=float) for k in order])):
            journal.add_check(s.gens, REWALK, np.array(chosen[k], dtype=float), outcome)
            failures[k] += 0 if outcome.valid else int(outcome.invalid is not None and outcome.invalid.counts_as_attempt)
            if on_walk is not None:
                on_walk(k, outcome)


def rewalk_summary(journal: Journal) -> list[dict[str, Any]]:
    """Per candidate, best mean first: its re-walks' fitness and speed, mean and sample std."""
    chosen = journal.meta(CANDIDATES) or []
    out = []
    for genome in chosen:
        walks = _rewalks(journal, genome)
        f = np.array([w["fitness"] for w in walks], dtype=float)
        v = np.array([w["speed"] for w in walks], dtype=float)
        out.append({
            "genome": genome, "walks": len(walks),
            "fitness_mean": float(f.mean()) if len(f) else float("nan"), "fitness_std": float(f.std(ddof=1)) if len(f) > 1 else float("nan"),
            "speed_mean": float(v.mean()) if len(v) else float("nan"), "speed_std": float(v.std(ddof=1)) if len(v) > 1 else float("nan"),
        })
    return sorted(out, key=lambda c: -c["fitness_mean"] if c["walks"] else float("inf"))


def rewalks_done(journal: Journal) -> bool:
    """Whether the final re-walk phase has nothing left to walk: none asked for, or every candidate re-walked ``rewalk`` times."""
    s = journal.settings
    chosen = journal.meta(CANDIDATES)
    return s.rewalk == 0 or (chosen is not None and all(len(_rewalks(journal, g)) >= s.rewalk for g in chosen))


def _rewalks(journal: Journal, genome: list[float]) -> list[dict[str, float]]:
    g = [float(x) for x in genome]
    return [{k: c[k] for k in ("fitness", "speed", "distance")} for c in journal.checks(REWALK) if c["valid"] and [float(x) for x in c["genome"]] == g]
