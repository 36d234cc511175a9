"""What a person reads at the end of a session and in its report: walk counts, the session's best and its genes.

One wording everywhere (the session summaries of ``evolve``, ``dry-run`` and
on-robot runs, and ``hilgait report``), so the numbers a user compares are
labelled the same way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from hilgait.gait.genome import decode, genes
from hilgait.morphology import Morphology, morphology
from hilgait.optimizer import Optimizer
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.rewalk import SessionBest, session_best


def plural(n: int, word: str) -> str:
    """'1 walk', '3 walks'."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def walk_counts(rows: list[dict[str, Any]], checks: list[dict[str, Any]]) -> str:
    """'24 valid and 2 invalid trials; 8 valid and 1 invalid checks and re-walks': every walk counts."""
    valid = sum(1 for r in rows if r["valid"] and not r["failed"])
    text = f"{valid} valid and {sum(1 for r in rows if not r['valid'])} invalid trials"
    if checks:
        ok = sum(1 for k in checks if k["valid"])
        text += f"; {ok} valid and {len(checks) - ok} invalid checks and re-walks"
    return text


def best_lines(best: SessionBest, morph: Morphology) -> list[str]:
    """The session's best as a person reads it: the rule and its estimate, the evidence, the genes, how to walk it."""
    return [
        f"session's best ({best.rule}): fitness {best.expected_fitness:.2f}{'' if best.rule == 'best single trial' else ' expected'};"
        f" {best.evidence()}",
        genes_line(best.genome, morph),
        f"      walk it: {best.play_line(morph.name)}",
    ]


def prior_line(stats: Mapping[str, float]) -> str | None:
    """How much the twin's prior explains (``loop.prior_stats``): its weight in bo's model and its rank correlation
    with the walked fitness; None without a prior."""
    if "prior_weight" not in stats:
        return None
    rho = stats["prior_spearman"]
    how = "learned" if stats["prior_learned"] else "fixed: a session started before the weight was learned"
    return (
        f"twin's prior: weight {stats['prior_weight']:.2f} ({how}; 1 = as the twin predicts, 0 = not used), Spearman rho "
        f"{'n/a' if math.isnan(rho) else f'{rho:.2f}'} of prior and walked fitness over {plural(int(stats['prior_trials']), 'trial')}"
    )


def prior_short(stats: Mapping[str, float]) -> str:
    """The live view's cell: 'weight 0.42, rho 0.31' ('' without a prior)."""
    if "prior_weight" not in stats:
        return ""
    rho = stats["prior_spearman"]
    return f"weight {stats['prior_weight']:.2f}, rho {'n/a' if math.isnan(rho) else f'{rho:.2f}'}"


def genes_line(genome: Sequence[float], morph: Morphology) -> str:
    """A genome's parameters in Table 1's units, indented under its summary line."""
    p = decode(genome, morph)
    scale = {g.name: 1000 if g.unit == "mm" else (180 / math.pi if "deg" in g.unit else 100) for g in genes(morph)}
    return "      " + ", ".join(f"{g.name} {getattr(p, g.name) * scale[g.name]:.0f} {g.unit}" for g in genes(morph))


def summary_lines(journal: Journal, opt: Optimizer, more: list[str]) -> list[str]:
    """The end of every session: why it stopped, every walk counted, the session's best (one rule), where the files are."""
    best = session_best(journal, opt)
    lines = [f"stopped: {'; '.join(opt.stop())}; {walk_counts(journal.trial_rows(), journal.checks())}"]
    if best is not None:
        lines += best_lines(best, morphology(journal.settings.morphology))
    return [*lines, f"session folder: {journal.folder}", *more]
