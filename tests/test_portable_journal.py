"""A journal resumes on another computer: the journaled batch wins over a recomputed ask.

"Another machine" is made on this one: the restored optimizer's asks are moved
by one ulp (what another CPU's numpy kernels or LAPACK do to a recomputed
float), and for CMA-ES an eigenvector's sign is flipped (what another LAPACK
may return). The session must still resume, walk nothing twice, lose nothing,
and tell what was walked. Journals from before batches (schema 1, 2) are
checked against the re-ask within ``OLD_JOURNAL_TOLERANCE``.
"""

from __future__ import annotations

import logging
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hilgait.optimizer import CMAES, BayesOpt, OptunaOptimizer, PaperGA, RandomSearch
from hilgait.trials.session.journal import Journal, JournalError
from hilgait.trials.session.loop import OLD_JOURNAL_TOLERANCE, run_session
from hilgait.trials.session.settings import SessionSettings
from tests.test_session import PeakEvaluator

SIZES = {"ga": (8, 4), "cmaes": (8, 4), "random": (4, 3), "bo": (4, 4), "optuna-tpe": (4, 3)}
CLASSES: dict[str, Any] = {"ga": PaperGA, "cmaes": CMAES, "random": RandomSearch, "bo": BayesOpt, "optuna-tpe": OptunaOptimizer}


def settings(kind: str) -> SessionSettings:
    pop, gens = SIZES[kind]
    return SessionSettings(morphology="active", optimizer=kind, pop=pop, gens=gens, seed=7)


def walked(folder: Path) -> list[tuple[int, int, list[float], float]]:
    """Every attempt journaled: (generation, slot, genome, fitness), in order."""
    with Journal.open(folder) as journal:
        return [(g, s, genome, r.fitness) for g, s, genome, r in journal.trial_results() if r is not None]


def another_machine(monkeypatch: pytest.MonkeyPatch, kind: str, ulps: float = 1.0) -> None:
    """From now on every ask the optimizer computes is moved by ``ulps`` ulp (toward 0.5: genes stay in [0, 1]);
    ``ulps`` > 1 moves it by that many times 1e-16-ish steps' worth: a relative ``ulps * eps``."""

    def move(a: np.ndarray) -> np.ndarray:
        if ulps == 1.0:
            return np.nextafter(a, 0.5)
        return np.clip(a + np.sign(0.5 - a) * ulps * np.finfo(float).eps, 0.0, 1.0)

    cls = CLASSES[kind]
    if kind in ("ga", "random"):  # their ask is the stored population: the restore is what another machine recomputes
        original = cls.from_state

        def from_state(state: dict[str, Any]) -> Any:
            opt = original(state)
            opt.population = move(opt.population)
            return opt

        monkeypatch.setattr(cls, "from_state", classmethod(lambda _cls, state: from_state(state)))
        return
    original_ask = cls.ask

    def ask(self: Any) -> np.ndarray:
        fresh = self._pending is None
        original_ask(self)
        if fresh:
            self._pending = move(self._pending)
        return self._pending.copy()

    monkeypatch.setattr(cls, "ask", ask)


def reference(folder: Path, kind: str) -> list[tuple[int, int, list[float], float]]:
    with Journal.create(folder, settings(kind)) as journal:
        run_session(journal, PeakEvaluator())
    return walked(folder)


def cut_session(folder: Path, kind: str, cut: int) -> None:
    with Journal.create(folder, settings(kind)) as journal, pytest.raises(KeyboardInterrupt):
        run_session(journal, PeakEvaluator(interrupt_after=cut))


@pytest.mark.parametrize("kind", ["ga", "cmaes", "random", "bo", "optuna-tpe"])
def test_a_journal_resumes_on_a_machine_that_asks_one_ulp_otherwise(tmp_path, monkeypatch, caplog, kind):
    pop, gens = SIZES[kind]
    ref = reference(tmp_path / "ref", kind)
    cut = pop + pop // 2  # in the middle of generation 1: its batch is journaled, half of it walked
    cut_session(tmp_path / "s", kind, cut)
    before = walked(tmp_path / "s")
    assert before == ref[:cut]  # the same machine, the same trials
    another_machine(monkeypatch, kind)
    with caplog.at_level(logging.WARNING), Journal.open(tmp_path / "s") as journal:
        opt = run_session(journal, PeakEvaluator())
        batches = [journal.batch(g) for g in range(gens)]
    after = walked(tmp_path / "s")
    assert after[:cut] == before  # nothing lost, nothing rewritten
    assert len(after) == pop * gens and sorted((g, s) for g, s, *_ in after) == [(g, s) for g in range(gens) for s in range(pop)]  # none twice
    assert [(g, s, genome) for g, s, genome, _ in after[: 2 * pop]] == [(g, s, genome) for g, s, genome, _ in ref[: 2 * pop]]  # the journal won
    for g, s, genome, _ in after:  # what was walked is what was journaled when asked
        assert batches[g] is not None and batches[g][s].tolist() == genome
    assert opt.generation == gens
    assert any("journaled batch differs" in r.getMessage() for r in caplog.records)  # reported, not refused


def test_a_cmaes_journal_resumes_where_another_lapack_flips_an_eigenvector(tmp_path, monkeypatch, caplog):
    ref = reference(tmp_path / "ref", "cmaes")
    cut = 3 * 8 + 3  # in generation 3: the replay of 3 told generations meets the flipped eigensystem
    cut_session(tmp_path / "s", "cmaes", cut)
    eigh = np.linalg.eigh

    def flipped(a: np.ndarray, *args: Any, **kwargs: Any) -> tuple[np.ndarray, np.ndarray]:
        w, v = eigh(a, *args, **kwargs)
        v = np.array(v, copy=True)
        v[:, 0] *= -1.0  # as valid an eigenvector as the other sign
        return w, v

    monkeypatch.setattr(np.linalg, "eigh", flipped)  # pycma's CMA_eigenmethod, resolved when the strategy is built
    with caplog.at_level(logging.WARNING), Journal.open(tmp_path / "s") as journal:
        run_session(journal, PeakEvaluator())
    after = walked(tmp_path / "s")
    assert len(after) == 8 * 4 and after[:cut] == ref[:cut]
    drifts = [r for r in caplog.records if "differ" in r.getMessage()]
    assert drifts, "the flipped eigenvector changed no ask: the test did not test it"


def test_same_machine_resume_still_agrees_exactly_with_the_uninterrupted_run(tmp_path):
    for kind in ("cmaes", "bo"):
        ref = reference(tmp_path / f"ref-{kind}", kind)
        pop, _ = SIZES[kind]
        cut_session(tmp_path / kind, kind, pop + 1)
        with Journal.open(tmp_path / kind) as journal:
            run_session(journal, PeakEvaluator())
            resumed = journal.last_state()
        assert walked(tmp_path / kind) == ref  # both sides computed here, in this run: bit for bit
        with Journal.open(tmp_path / f"ref-{kind}") as journal:
            assert journal.last_state() == resumed


def _as_schema_2(folder: Path) -> None:
    """The journal as hilgait wrote it before batches: no batch rows, user_version 2."""
    db = sqlite3.connect(folder / "journal.sqlite")
    with db:
        db.execute("DROP TABLE batches")
    db.execute("PRAGMA user_version = 2")
    db.close()


def test_a_journal_from_before_batches_resumes_within_the_tolerance_and_gains_batches(tmp_path, monkeypatch):
    ref = reference(tmp_path / "ref", "cmaes")
    cut_session(tmp_path / "s", "cmaes", 8 + 4)
    _as_schema_2(tmp_path / "s")
    another_machine(monkeypatch, "cmaes")  # a float's noise: far inside the tolerance
    with Journal.open(tmp_path / "s") as journal:
        run_session(journal, PeakEvaluator())
        assert journal.batch(1) is not None and journal.batch(1)[:4].tolist() == [genome for g, _, genome, _ in ref if g == 1][:4]
    assert len(walked(tmp_path / "s")) == 32


def test_a_journal_from_before_batches_that_does_not_match_the_re_ask_is_refused_naming_both(tmp_path, monkeypatch):
    cut_session(tmp_path / "s", "cmaes", 8 + 4)
    _as_schema_2(tmp_path / "s")
    another_machine(monkeypatch, "cmaes", ulps=1e8)  # ~2e-8 per gene: beyond the tolerance
    assert 1e8 * np.finfo(float).eps > OLD_JOURNAL_TOLERANCE
    with Journal.open(tmp_path / "s") as journal, pytest.raises(JournalError, match=r"journal \[.*re-ask \[.*differs by"):
        run_session(journal, PeakEvaluator())
    assert len(walked(tmp_path / "s")) == 12  # refused before walking anything
