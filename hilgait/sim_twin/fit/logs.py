"""The logs a fit reads: trial logs found in folders and files, loaded and checked, split by genome; and a fast logged "reality".

A servo bench log (``twin record --bench``) is checked as it is loaded: one
whose hub moved or whose feet touched the floor is refused, naming the file
(``trial.bench.check_bench``).

Validation holds out whole gaits (``split_by_genome``: every walk of a genome
goes to the same side; a seeded ``holdout`` fraction, at least
``MIN_HOLDOUT`` genomes, is held out).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.gait.controller import joint_trajectory
from hilgait.morphology import morphology
from hilgait.sim_twin.evaluate import RealityEvaluator
from hilgait.sim_twin.fit.spec import FitError
from hilgait.sim_twin.physics import TwinPhysics
from hilgait.trial.bench import check_bench, is_bench
from hilgait.trial.log import LogError, TrialRecord, load_log, recorder_for, trial_header
from hilgait.trial.loop import run_trial
from hilgait.trial.outcome import Outcome
from hilgait.trial.plan import TrialConfig

MIN_HOLDOUT = 3  # held-out genomes, at least


class LoggedReality:
    """The fast "reality" path with trial logs: ``RealityEvaluator``'s trials (numbered, drawn per trial), each
    walked with a ``TickRecorder``, as an ``Evaluator`` whose outcomes carry their log (a session journals it)."""

    def __init__(self, morphology_name: str, config: TrialConfig = TrialConfig(), physics: TwinPhysics = TwinPhysics(), first_trial: int = 1) -> None:
        self.reality = RealityEvaluator(morphology_name, config, physics, first_trial)
        self.config = config

    def walk(self, genome: np.ndarray) -> Outcome:
        """One trial on the reality rig: its result and its log (``Outcome.log``; the header as a rig's, the result in it)."""
        ev = self.reality
        k = ev.next_trial
        ev.next_trial = k + 1
        twin = ev.twin
        genome = np.asarray(genome, dtype=float)
        twin.reset(joint_trajectory(genome, ev.morphology, np.zeros(1), self.config.timing).q[0], k)
        rec = recorder_for(ev.morphology.name, self.config)
        with twin:
            result = run_trial(twin, twin.odometer, genome, self.config, rec)
        header = {
            **trial_header(ev.morphology.name, self.config, genome), "valid": True, "reason": None, "result": result.to_dict(),
            "source": {"robot": "reality", "trial": k},
        }
        return Outcome(result, log=rec.record(header))

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            yield self.walk(g)

    def close(self) -> None:
        self.reality.close()


def collect_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Log files from files and folders: a session folder (its ``logs/*.npz``), an export folder (``*.json``), or single files."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted((p / "logs").glob("*.npz")) if (p / "logs").is_dir() else []
            found = found or sorted(p.glob("*.npz")) or sorted(p.glob("*.json"))
            if not found:
                raise FitError(f"{p}: no trial logs in it (a session folder's logs/*.npz, or exported *.json + *.csv)")
            out.extend(found)
        elif p.exists():
            out.append(p)
        else:
            raise LogError(f"trial log {p}: no such file or folder")
    return out


def load_logs(paths: Sequence[Path]) -> tuple[list[TrialRecord], list[Path], list[str]]:
    """The valid, complete logs of one morphology (refused, naming the file, when another's is among them); notes on what was skipped."""
    records: list[TrialRecord] = []
    used: list[Path] = []
    notes: list[str] = []
    skipped = 0
    for path in paths:
        rec = load_log(path)
        if not rec.valid:
            skipped += 1
            continue
        if records and rec.morphology != records[0].morphology:
            raise FitError(f"trial log {path}: a {rec.morphology} robot's log among {records[0].morphology} logs ({used[0]})", "fit one morphology at a time")
        if is_bench(rec):
            check_bench(rec, path, morphology(rec.morphology))
        records.append(rec)
        used.append(path)
    if skipped:
        notes.append(f"{skipped} logs of invalid trials left out")
    return records, used, notes


def genome_groups(records: Sequence[TrialRecord]) -> list[list[int]]:
    """Indices of the records walking the same genome (a log without one is a group of its own), in first-walk order."""
    groups: dict[Any, list[int]] = {}
    for i, r in enumerate(records):
        g = r.genome
        key = ("log", i) if g is None else tuple(np.round(g, 9))
        groups.setdefault(key, []).append(i)
    return list(groups.values())


def split_by_genome(records: Sequence[TrialRecord], holdout: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, test) record indices: a seeded ``holdout`` fraction of the genomes (at least 3) held out with all their walks."""
    groups = genome_groups(records)
    order = np.random.default_rng(seed).permutation(len(groups))
    n_test = max(MIN_HOLDOUT, round(holdout * len(groups)))
    test = sorted(i for g in order[:n_test] for i in groups[g])
    train = sorted(i for g in order[n_test:] for i in groups[g])
    return train, test


def required_genomes(n_params: int) -> int:
    """Genomes a fit of ``n_params`` needs: 2 per parameter to train on, plus the held-out ones."""
    return 2 * n_params + MIN_HOLDOUT
