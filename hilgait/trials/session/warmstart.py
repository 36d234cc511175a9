"""Warm start: the best genomes of an earlier session (usually on the twin), to inject into a new one."""

from __future__ import annotations

from pathlib import Path

from hilgait.errors import UserError
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.settings import SessionSettings


def seeds_from(folder: str | Path, morphology_name: str, n: int) -> tuple[tuple[float, ...], ...]:
    """The ``n`` best distinct valid genomes of the session in ``folder`` (none when ``folder`` is empty)."""
    if not str(folder):
        return ()
    with Journal.open(folder) as journal:
        theirs = journal.settings.morphology
        if theirs != morphology_name:
            raise UserError(
                f"--seed-from {folder}: that session evolved the {theirs} morphology, this one is {morphology_name}",
                "seed from a session of the same morphology",
            )
        rows = sorted((r for r in journal.trial_rows() if r["valid"]), key=lambda r: (-r["fitness"], r["id"]))
        genomes = journal.genomes([r["id"] for r in rows])
    out: list[tuple[float, ...]] = []
    for g in genomes:
        t = tuple(float(x) for x in g)
        if t not in out:
            out.append(t)
        if len(out) == n:
            break
    if not out:
        raise UserError(f"--seed-from {folder}: that session has no valid trial yet", "seed from a session that has walked at least one genome")
    return tuple(out)


def with_seeds(settings: SessionSettings) -> SessionSettings:
    """The settings with the warm start's genomes read from ``seed_from`` (once, when the session is created)."""
    if not settings.seed_from or settings.seed_genomes:
        return settings
    return settings.with_values(seed_genomes=seeds_from(settings.seed_from, settings.morphology, settings.pop))
