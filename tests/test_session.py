"""Evolution sessions: journaling, exact resume after an interruption, invalid trials, exports."""

from __future__ import annotations

import contextlib
import csv
import json
import sqlite3
from collections.abc import Iterator, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.result import TrialResult
from hilgait.trials.app.export import export_session
from hilgait.trials.evaluation.twin import SerialEvaluator
from hilgait.trials.session.journal import Journal, JournalError
from hilgait.trials.session.loop import MAX_UNCOUNTED, TrialError, finished_optimizer, run_session
from hilgait.trials.session.settings import SessionSettings, SettingsError


def peak_result(x: np.ndarray) -> TrialResult:
    f = float(100.0 * np.exp(-4.0 * ((x - 0.7) ** 2).sum()))
    return TrialResult(fitness=f, distance=f / 100, speed=f / 1200, joint_travel=float(x.sum()), clamped=0, period_distance=(f / 200, f / 200))


class PeakEvaluator:
    """A cheap deterministic trial source; fails as a robot would when told to."""

    def __init__(self, interrupt_after: int | None = None, invalid_first: set[int] | None = None) -> None:
        self.calls, self.interrupt_after, self.invalid_first = 0, interrupt_after, invalid_first or set()

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            if self.interrupt_after is not None and self.calls >= self.interrupt_after:
                raise KeyboardInterrupt
            self.calls += 1
            if self.calls in self.invalid_first:
                yield Outcome.failed(Invalid.OVERHEAT, "servo 3 above 70 C")
            else:
                yield Outcome(peak_result(g))

    def close(self) -> None:
        pass


def journal_rows(folder):
    """The valid trials by (generation, slot) and the generation statistics: what resume must reproduce."""
    with Journal.open(folder) as journal:
        trials = sorted((g, s, genome, r) for g, s, genome, r in journal.trial_results() if r is not None)
        return trials, journal.generations()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = {}
    for kind in ("ga", "cmaes"):
        folder = tmp_path_factory.mktemp(f"ref-{kind}")
        s = SessionSettings(morphology="active", optimizer=kind, pop=8, gens=4, seed=7)
        with Journal.create(folder, s) as journal:
            opt = run_session(journal, PeakEvaluator())
        out[kind] = (opt.state(), journal_rows(folder))
    return out


@settings(max_examples=12, deadline=None)
@given(kind=st.sampled_from(["ga", "cmaes"]), cut=st.integers(0, 31), second_cut=st.integers(0, 31))
def test_resume_after_interruptions_anywhere_is_bit_for_bit(tmp_path_factory, reference, kind, cut, second_cut):
    folder = tmp_path_factory.mktemp("cut")
    s = SessionSettings(morphology="active", optimizer=kind, pop=8, gens=4, seed=7)
    with Journal.create(folder, s) as journal, pytest.raises(KeyboardInterrupt):
        run_session(journal, PeakEvaluator(interrupt_after=cut))
    try:
        with Journal.open(folder) as journal:
            opt = run_session(journal, PeakEvaluator(interrupt_after=second_cut))
    except KeyboardInterrupt:
        with Journal.open(folder) as journal:
            opt = run_session(journal, PeakEvaluator())
    state, rows = reference[kind]
    assert opt.state() == state
    assert journal_rows(folder) == rows
    with Journal.open(folder) as journal:
        assert journal.count_trials() == (32, 0)  # every trial exactly once


def test_invalid_trials_are_rerun_and_journaled(tmp_path, reference):
    s = SessionSettings(morphology="active", optimizer="ga", pop=8, gens=4, seed=7)
    with Journal.create(tmp_path, s) as journal:
        opt = run_session(journal, PeakEvaluator(invalid_first={2, 12, 13}))
        counts, rows = journal.count_trials(), journal.trial_rows()
    assert opt.state() == reference["ga"][0]
    assert counts == (32, 3)
    invalid = [(r["invalid"], r["reason"]) for r in rows if not r["valid"]]
    assert invalid == [(Invalid.OVERHEAT, "overheat: servo 3 above 70 C")] * 3


def test_a_genome_that_keeps_failing_is_recorded_as_failed_and_the_session_goes_on(tmp_path):
    class Blocking(PeakEvaluator):
        """Genomes whose first gene is above 0.5 always block a joint; the others walk."""

        def evaluate(self, genomes):
            for g in genomes:
                yield Outcome.failed(Invalid.OVERLOAD, "servo 2 blocked") if g[0] > 0.5 else Outcome(peak_result(g))

    s = SessionSettings(morphology="nofoot", optimizer="random", pop=6, gens=2, seed=4, max_attempts=2)
    with Journal.create(tmp_path, s) as journal:
        opt = run_session(journal, Blocking())
        rows = journal.trial_rows()
        best = journal.best()
    assert opt.generation == 2
    failed = [r for r in rows if r["failed"]]
    assert failed and all(r["valid"] and r["distance"] == 0.0 and r["fitness"] < -0.5 * s.periods for r in failed)
    blocked = [r for r in rows if r["invalid"] is Invalid.OVERLOAD]
    assert len(blocked) == 2 * len(failed)  # each failed genome used its two attempts first
    assert best is not None and not any(r["id"] == best["trial"] for r in failed)


def test_journal_refuses_to_overwrite_or_open_nothing(tmp_path):
    s = SessionSettings(pop=4, gens=1)
    Journal.create(tmp_path, s).close()
    with pytest.raises(JournalError, match="--resume"):
        Journal.create(tmp_path, s).close()
    with pytest.raises(JournalError, match="is not a session folder"):
        Journal.open(tmp_path / "nothing")
    with pytest.raises(SettingsError, match="optimizer: 'pso' is not one of"):
        SessionSettings(optimizer="pso")


def test_twin_session_resumes_exactly_and_exports(tmp_path):
    s = SessionSettings(morphology="static", optimizer="ga", pop=8, gens=2, seed=3, periods=2, warmup_periods=1)
    twin = SerialEvaluator("static", s.trial_config())

    class Interrupting:
        def __init__(self, after):
            self.after, self.n = after, 0

        def evaluate(self, genomes):
            for outcome in twin.evaluate(genomes):
                if self.n == self.after:
                    raise KeyboardInterrupt
                self.n += 1
                yield outcome

    with Journal.create(tmp_path / "full", s) as journal:
        full = run_session(journal, twin)
    with Journal.create(tmp_path / "cut", s) as journal, pytest.raises(KeyboardInterrupt):
        run_session(journal, Interrupting(11))
    resumed = Interrupting(None)
    with Journal.open(tmp_path / "cut") as journal:
        assert run_session(journal, resumed).state() == full.state()
        files = export_session(journal)
    assert resumed.n == 16 - 11
    assert journal_rows(tmp_path / "cut") == journal_rows(tmp_path / "full")
    twin.close()

    with open(files["evaluations.csv"]) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 16 and {"fitness", "distance", "speed", "touch_down_x"} <= set(rows[0])
    with open(files["generations.csv"]) as fh:
        gens = list(csv.DictReader(fh))
    assert [int(g["generation"]) for g in gens] == [0, 1]
    best = json.loads(files["best.json"].read_text())
    assert best["fitness"] == max(float(r["fitness"]) for r in rows)
    assert len(best["genes"]) == 6
    assert json.loads(files["settings.json"].read_text())["morphology"] == "static"
    assert files["fitness.png"].read_bytes()[:4] == b"\x89PNG"


def test_evolve_command_writes_a_session_and_resume_keeps_its_settings(tmp_path, capsys):
    from hilgait.cli import main

    out = tmp_path / "ev"
    argv = ["evolve", "--morphology", "nofoot", "--optimizer", "random", "--pop", "4", "--gens", "2", "--periods", "1", "--warmup", "0", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"session folder: {out}" in printed and "fitness.png" in printed
    with Journal.open(out) as journal:
        assert journal.count_trials() == (8, 0)
    assert main(["evolve", "--resume", str(out), "--pop", "8"]) == 2
    assert "drop --pop" in capsys.readouterr().err
    assert main(["evolve", "--resume", str(out), "--workers", "1"]) == 0  # finished: nothing re-run
    with Journal.open(out) as journal:
        assert journal.count_trials() == (8, 0)
    assert main(argv) == 2  # the folder holds a session already
    assert "--resume" in capsys.readouterr().err


def test_operator_actions_never_count_as_attempts_and_host_overruns_are_capped(tmp_path):
    class Interrupted(PeakEvaluator):
        """The first slot is paused five times, then skipped twice, then walks; the rest walk at once."""

        def __init__(self, kinds):
            super().__init__()
            self.kinds = list(kinds)

        def evaluate(self, genomes):
            for g in genomes:
                yield Outcome.failed(self.kinds.pop(0), "by the operator") if self.kinds else Outcome(peak_result(g))

    s = SessionSettings(morphology="nofoot", optimizer="random", pop=4, gens=1, max_attempts=3)
    with Journal.create(tmp_path / "ops", s) as journal:
        run_session(journal, Interrupted([Invalid.PAUSED] * 5 + [Invalid.SKIPPED] * 2))
        assert journal.count_trials() == (4, 7)  # every interruption journaled, none counted against the genome

    with Journal.create(tmp_path / "host", s) as journal, pytest.raises(TrialError, match="could not keep the tick"):
        run_session(journal, Interrupted([Invalid.OVERRUN] * 1000))
    with Journal.open(tmp_path / "host") as journal:
        assert journal.count_trials() == (0, 4 * MAX_UNCOUNTED)  # an overloaded host does not spin forever


def test_an_on_robot_session_ends_by_rewalking_its_top_candidates(tmp_path, capsys):
    """On the twin through the rig path (simulated time): 2 candidates x 2 walks, journaled as checks, reported as mean +/- std."""
    from hilgait.cli import main
    from hilgait.trials.session.rewalk import REWALK, rewalk_summary, walks_by_genome

    config = tmp_path / "twin.toml"
    config.write_text('[rig]\nrobot = "twin"\nmorphology = "nofoot"\n[session]\noptimizer = "random"\npop = 4\ngens = 2\nperiods = 1\nwarmup_periods = 0\n'
                      'move_s = 0.2\nreference_every = 0\nrewalk = 2\nrewalk_top = 2\n')
    out = tmp_path / "s"
    assert main(["evolve", "--config", str(config), "--no-live", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    best_line = next(line for line in printed.splitlines() if line.startswith("session's best (best re-walked mean): fitness "))
    walks = [line.split(":")[0] for line in printed.splitlines() if line.startswith(("generation ", "re-walk ", "elite "))]
    assert walks[:4] == [f"generation 1 trial {k}/4" for k in range(1, 5)] and "generation 2 trial 4/4" in walks  # counted from 1
    assert [w for w in walks if w.startswith("re-walk")] == [f"re-walk {k}/4" for k in range(1, 5)]  # not "trial 1/1" four times
    assert not any(w.startswith("generation 3") for w in walks)
    with Journal.open(out) as journal:
        rewalks = journal.checks(REWALK)
        summary = rewalk_summary(journal)
        evidence = walks_by_genome(journal)[tuple(summary[0]["genome"])]
        top = sorted(journal.trial_rows(), key=lambda r: -r["fitness"])[0]
    assert len(evidence) >= 3 and f"{len(evidence)} walks: " in best_line  # its trial, elite checks and 2 re-walks: the evidence for the one best
    assert len(rewalks) == 4 and all(c["valid"] for c in rewalks)
    assert [c["walks"] for c in summary] == [2, 2]
    assert summary[0]["fitness_mean"] >= summary[1]["fitness_mean"]
    assert summary[0]["speed_mean"] == pytest.approx(top["speed"], rel=0.05)  # the twin walks a gait (almost) the same way twice

    with Journal.open(out) as journal:
        assert finished_optimizer(journal) is not None  # ended: a resume would only print its summary
    with sqlite3.connect(out / "journal.sqlite") as db:  # a crash before the last re-walk was journaled
        db.execute("DELETE FROM checks WHERE id = (SELECT max(id) FROM checks)")
    db.close()
    with Journal.open(out) as journal:
        assert finished_optimizer(journal) is None
    assert main(["evolve", "--resume", str(out), "--no-live"]) == 0
    assert "nothing is left to walk" not in capsys.readouterr().out  # the rig opened for the missing re-walk
    with Journal.open(out) as journal:
        assert len(journal.checks(REWALK)) == 4 and finished_optimizer(journal) is not None


@pytest.mark.parametrize("cut", [2, 6, 10])
def test_a_bo_session_with_a_prior_resumes_exactly_and_tells_failed_genomes_as_infeasible(tmp_path, cut):
    from hilgait.optimizer import Prior
    from hilgait.trials.session.loop import PRIOR

    rng = np.random.default_rng(3)
    candidates = rng.random((60, 6))
    prior = Prior(candidates, np.array([peak_result(x).fitness - 5.0 for x in candidates]), source="test")

    class Blocky(PeakEvaluator):
        def evaluate(self, genomes):
            for g in genomes:
                if self.interrupt_after is not None and self.calls >= self.interrupt_after:
                    raise KeyboardInterrupt
                self.calls += 1
                yield Outcome.failed(Invalid.OVERLOAD, "blocked") if g[0] > 0.75 else Outcome(peak_result(g))

    s = SessionSettings(morphology="nofoot", optimizer="bo", pop=3, gens=4, budget=12, seed=2, max_attempts=1)

    def run(folder, interrupt):
        with Journal.create(folder, s, {PRIOR: prior.to_json()}) as journal, pytest.raises(KeyboardInterrupt) if interrupt else contextlib.nullcontext():
            return run_session(journal, Blocky(interrupt_after=interrupt))

    whole = run(tmp_path / "whole", None)
    run(tmp_path / "cut", cut)
    with Journal.open(tmp_path / "cut") as journal:
        resumed = run_session(journal, Blocky())
        state = journal.last_state()[1]
    assert resumed.state(prior_arrays=False) == whole.state(prior_arrays=False)
    assert len(json.dumps(state)) < len(json.dumps(prior.to_json()))  # the prior's arrays are stored once, in the meta, not in every state
    with Journal.open(tmp_path / "whole") as journal:
        failed = sum(r["failed"] for r in journal.trial_rows())
    assert failed > 0  # the test exercises failed genomes
    assert len(state["X_infeasible"]) == failed and len(state["y"]) == 12 - failed  # told as infeasible, never as a fitness
