"""The rig as a factor: how differently a fleet's rigs walk the same gaits (``report``, ``compare --by rig``).

Two estimates per rig, each a mean with a bootstrap interval (``stats.bootstrap_ci``):

- the reference gait: the rig's reference walks' speeds (every rig walks the
  same reference gait, so the means compare directly);
- the shared candidates: every genome walked on two or more rigs (population
  trials, elite checks, final re-walks), each walk's speed minus that genome's
  mean over all its walks; a rig's mean of these is its offset from the
  fleet's average, the genome's own speed taken out (0 on one rig).

The rig effect is the largest difference between two rigs' reference means,
with the bootstrap interval of that difference.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilgait.trials.app.compare.stats import bootstrap_ci, bootstrap_difference_ci
from hilgait.trials.session.journal import Journal


@dataclass(frozen=True)
class RigEffect:
    """One rig's walks as estimates: its reference gait's speeds and its offsets on the shared candidates (m/s)."""

    rig: str
    reference: tuple[float, ...]
    shared: tuple[float, ...]  # per walk: speed - that genome's mean over every rig

    def reference_mean(self) -> float:
        return float(np.mean(self.reference)) if self.reference else float("nan")

    def shared_mean(self) -> float:
        return float(np.mean(self.shared)) if self.shared else float("nan")


def rig_walks(journal: Journal) -> dict[str, list[tuple[str, tuple[float, ...], float]]]:
    """rig -> its valid walks as (kind, genome, speed): trials ("trial"), and checks by their kind."""
    out: dict[str, list[tuple[str, tuple[float, ...], float]]] = {}
    walked = [r for r in journal.trial_rows() if r["valid"] and not r["failed"] and r["rig"]]
    for r, genome in zip(walked, journal.genomes([r["id"] for r in walked])):
        out.setdefault(r["rig"], []).append(("trial", tuple(float(x) for x in genome), float(r["speed"])))
    for c in journal.checks():
        if c["valid"] and c["rig"]:
            out.setdefault(c["rig"], []).append((c["kind"], tuple(float(x) for x in c["genome"]), float(c["speed"])))
    return out


def rig_effects(journal: Journal) -> list[RigEffect]:
    """Each rig's estimates (module docstring), by name; empty for a session on one rig."""
    walks = rig_walks(journal)
    by_genome: dict[tuple[float, ...], list[tuple[str, float]]] = {}
    for rig, ws in walks.items():
        for kind, genome, speed in ws:
            if kind != "reference":
                by_genome.setdefault(genome, []).append((rig, speed))
    shared = {g: float(np.mean([v for _, v in w])) for g, w in by_genome.items() if len({r for r, _ in w}) >= 2}
    out = []
    for rig in sorted(walks):
        ref = tuple(v for kind, _, v in walks[rig] if kind == "reference")
        dev = tuple(v - shared[g] for kind, g, v in walks[rig] if kind != "reference" and g in shared)
        out.append(RigEffect(rig, ref, dev))
    return out


def _ci(x: Sequence[float]) -> str:
    ci = bootstrap_ci(x)
    return f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci is not None else ""


def rig_lines(effects: Sequence[RigEffect]) -> list[str]:
    """The report's lines on the rig effect: one per rig, then the largest reference difference with its interval."""
    if len(effects) < 2:
        return []
    lines = []
    for e in effects:
        ref = f"reference gait {e.reference_mean():.3f}{_ci(e.reference)} m/s ({len(e.reference)} walks)" if e.reference else "no reference walk"
        shared = (
            f"shared candidates {e.shared_mean():+.3f}{_ci(e.shared)} m/s from the fleet's mean ({len(e.shared)} walks)" if e.shared else "no shared gait"
        )
        lines.append(f"rig {e.rig}: {ref}; {shared}")
    walked = [e for e in effects if e.reference]
    if len(walked) >= 2:
        hi, lo = max(walked, key=RigEffect.reference_mean), min(walked, key=RigEffect.reference_mean)
        ci = bootstrap_difference_ci(hi.reference, lo.reference)
        within = f", 95 % CI [{ci[0]:.3f}, {ci[1]:.3f}]" if ci is not None else ""
        lines.append(f"rig effect: the reference gait walks {hi.reference_mean() - lo.reference_mean():.3f} m/s faster on {hi.rig} than on {lo.rig}{within}")
    return lines


def rig_rows(folder_name: str, effects: Sequence[RigEffect]) -> list[dict[str, Any]]:
    """``compare --by rig``'s CSV rows: one per session and rig."""
    rows = []
    for e in effects:
        ref_ci, shared_ci = bootstrap_ci(e.reference), bootstrap_ci(e.shared)
        rows.append({
            "session": folder_name, "rig": e.rig, "reference_walks": len(e.reference), "reference_speed": e.reference_mean(),
            "reference_low": ref_ci[0] if ref_ci else None, "reference_high": ref_ci[1] if ref_ci else None,
            "shared_walks": len(e.shared), "shared_offset": e.shared_mean(),
            "shared_low": shared_ci[0] if shared_ci else None, "shared_high": shared_ci[1] if shared_ci else None,
        })
    return rows
