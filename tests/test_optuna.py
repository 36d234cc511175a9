"""Optuna's TPE and CMA-ES samplers as hilgait optimizers: the ask/tell contract, exact resume by replay, failed trials, the CLI."""

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from hilgait.errors import UserError
from hilgait.optimizer import OptunaOptimizer, make_optimizer, optuna_samplers, restore
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.result import TrialResult
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import run_session
from hilgait.trials.session.settings import SessionSettings, SettingsError

optuna = pytest.importorskip("optuna")
pytest.importorskip("cmaes")

KINDS = ("optuna-tpe", "optuna-cmaes")


def sphere(x: np.ndarray) -> np.ndarray:
    return -((x - 0.3) ** 2).sum(axis=1)


def run(opt, gens: int, fitness=sphere) -> list[np.ndarray]:
    asked = []
    for _ in range(gens):
        x = opt.ask()
        asked.append(x)
        opt.tell(x, fitness(x))
    return asked


def holey(x: np.ndarray) -> np.ndarray:
    """The sphere, with the genomes whose first gene is above 0.8 failing (NaN)."""
    return np.where(x[:, 0] > 0.8, np.nan, sphere(x))


@pytest.mark.parametrize("kind", KINDS)
def test_same_seed_same_asks_and_genes_in_unit_cube(kind):
    a = run(make_optimizer(kind, 6, seed=3, pop=5, generations=6), 6)
    b = run(make_optimizer(kind, 6, seed=3, pop=5, generations=6), 6)
    c = run(make_optimizer(kind, 6, seed=4, pop=5, generations=6), 6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])
    assert all(x.shape == (5, 6) and x.min() >= 0.0 and x.max() <= 1.0 for x in a)


@pytest.mark.parametrize("kind", KINDS)
def test_resume_through_json_is_exact_with_injections_and_failed_trials(kind):
    def fresh():
        opt = make_optimizer(kind, 7, seed=9, pop=4, generations=8)
        opt.inject([[0.9] * 7])  # fails (first gene > 0.8): a failed injected genome is replayed too
        return opt

    def drive(opt, gens):  # a mid-run warm start before generation 3's ask, wherever the run was cut
        asked = []
        for _ in range(gens):
            if opt.generation == 3:
                opt.inject([[0.25] * 7, [0.5] * 7])
            asked += run(opt, 1, holey)
        return asked

    reference = fresh()
    asked = drive(reference, 8)
    for cut in (0, 2, 3, 5, 8):
        opt = fresh()
        drive(opt, cut)
        text = json.dumps(opt.state(), allow_nan=False)  # plain JSON: a failed trial is null, not NaN
        resumed = restore(json.loads(text))
        assert isinstance(resumed, OptunaOptimizer) and resumed.generation == cut
        if cut < 8 and cut != 3:  # (at 3 the warm start comes before the ask)
            assert np.array_equal(resumed.ask(), asked[cut])
        rest = drive(resumed, 8 - cut)
        assert len(rest) == 8 - cut and all(np.array_equal(a, b) for a, b in zip(asked[cut:], rest))
        assert resumed.state() == reference.state()
        assert resumed.stop() == reference.stop() == ["generations: 8 >= 8"]
    assert any(v is None for gen in reference.state()["told"] for v in gen)  # the test exercises failed trials


def test_a_state_that_does_not_replay_is_a_clear_value_error():
    opt = make_optimizer("optuna-tpe", 5, seed=1, pop=3, generations=4)
    run(opt, 2)
    state = json.loads(json.dumps(opt.state()))
    state["asked"][1][0][0] = 0.123  # as if another Optuna had sampled it
    with pytest.raises(ValueError, match=r"does not replay: Optuna .* generation 2 "):  # counted from 1, as everywhere a person reads
        restore(state)
    state = json.loads(json.dumps(opt.state()))
    state["told"].pop()
    with pytest.raises(ValueError, match="inconsistent"):
        restore(state)


@pytest.mark.parametrize("kind", KINDS)
def test_ask_is_the_same_batch_until_tell(kind):
    opt = make_optimizer(kind, 6, seed=2, pop=4, generations=3)
    x = opt.ask()
    assert np.array_equal(x, opt.ask()) and np.array_equal(x, opt.ask())
    opt.ask()[0, 0] = 2.0  # a copy: the caller cannot change the pending batch
    assert np.array_equal(x, opt.ask()) and len(opt._study.trials) == 4  # asked once: 4 pending trials
    opt.tell(x, sphere(x))
    y = opt.ask()
    assert not np.array_equal(y, x) and np.array_equal(y, opt.ask())
    assert opt.generation == 1 and len(opt._study.trials) == 8


@pytest.mark.parametrize("kind", KINDS)
def test_inject_puts_genomes_first_exactly(kind):
    seeds = [[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [1.0 / 3] * 6]
    opt = make_optimizer(kind, 6, seed=5, pop=4, generations=3)
    opt.inject(seeds)
    x = opt.ask()
    assert np.array_equal(x[:2], seeds)  # bit for bit, not round-tripped through a transform
    with pytest.raises(ValueError, match="before this generation's ask"):
        opt.inject([[0.5] * 6])
    opt.tell(x, sphere(x))
    opt.inject([[0.7] * 6])
    assert np.array_equal(opt.ask()[0], [0.7] * 6)
    fresh = make_optimizer(kind, 6, seed=5, pop=4, generations=3)
    fresh.inject([[0.5] * 6] * 3)
    with pytest.raises(ValueError, match="at most 1 genomes"):  # the batch holds pop = 4
        fresh.inject([[0.5] * 6] * 2)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        fresh.inject([[1.5] * 6])


@pytest.mark.parametrize("kind", KINDS)
def test_nan_is_a_failed_trial_and_the_run_goes_on(kind):
    opt = make_optimizer(kind, 6, seed=8, pop=6, generations=6)
    assert opt.accepts_infeasible
    for g in range(6):
        x = opt.ask()
        f = sphere(x)
        f[::2] = np.nan  # half of every batch fails
        if g == 0:
            f[:] = np.nan  # and all of the first
        opt.tell(x, f)
    assert opt.generation == 6 and opt.stop()
    states = [t.state for t in opt._study.trials]
    assert states.count(optuna.trial.TrialState.FAIL) == 6 + 5 * 3 and states.count(optuna.trial.TrialState.COMPLETE) == 5 * 3
    assert opt.state()["told"][0] == [None] * 6


def test_bad_tells_are_refused():
    opt = make_optimizer("optuna-tpe", 5, seed=1, pop=4, generations=3)
    x = opt.ask()
    f = sphere(x)
    with pytest.raises(ValueError, match="exactly the 4 genomes"):
        opt.tell(x[::-1], f)
    with pytest.raises(ValueError, match="exactly the 4 genomes"):
        opt.tell(x[:3], f[:3])
    with pytest.raises(ValueError, match="one fitness per genome"):
        opt.tell(x, f[:3])
    with pytest.raises(ValueError, match="inf"):
        opt.tell(x, np.where(np.arange(4) == 1, np.inf, f))
    assert opt.generation == 0 and np.array_equal(opt.ask(), x)  # a refused tell changes nothing
    opt.tell(x, f)
    assert opt.generation == 1


@pytest.mark.parametrize("kind", KINDS)
def test_it_optimizes_a_smooth_function(kind):
    opt = make_optimizer(kind, 6, seed=1, pop=8, generations=15)
    asked = run(opt, 15)
    first, last = sphere(asked[0]).max(), max(sphere(a).max() for a in asked[-3:])
    assert last > first + 0.1 and last > -0.05  # the first batch is random: ~-0.3 at best in 6-d


def test_settings_and_quiet_optuna():
    with pytest.raises(ValueError, match="budget: only for the bo optimizer"):
        make_optimizer("optuna-tpe", 6, 1, 4, 3, budget=12)
    for name, value in (("budget", 12), ("initial", 4), ("prior", "twin")):
        with pytest.raises(SettingsError, match=f"{name}: only for the bo optimizer, not 'optuna-cmaes'"):
            SessionSettings(optimizer="optuna-cmaes", **{name: value})
    with pytest.raises(UserError, match="CMA-ES population must be >= 2"):
        make_optimizer("optuna-cmaes", 6, 1, 1, 3)
    with pytest.raises(UserError, match="generations must be >= 1"):
        make_optimizer("optuna-tpe", 6, 1, 4, 0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for kind in KINDS:
            opt = make_optimizer(kind, 6, 1, 4, 4)
            opt.inject([[0.5] * 6])
            run(opt, 4)
    assert not caught  # ExperimentalWarnings (multivariate, constant_liar in Optuna 4) are silenced where the sampler is built
    assert optuna.logging.get_verbosity() == logging.WARNING  # no log line per trial


def test_without_optuna_the_kinds_are_a_user_error_naming_the_extra(monkeypatch):
    monkeypatch.setattr(optuna_samplers, "optuna", None)
    with pytest.raises(UserError, match=r"needs the optuna package.*pip install 'hilgait\[optuna\]'"):
        make_optimizer("optuna-tpe", 6, 1, 4, 3)
    monkeypatch.undo()
    monkeypatch.setattr(optuna_samplers, "cmaes", None)
    with pytest.raises(UserError, match=r"needs the cmaes package.*pip install 'hilgait\[optuna\]'"):
        make_optimizer("optuna-cmaes", 6, 1, 4, 3)
    make_optimizer("optuna-tpe", 6, 1, 4, 3)  # TPE does not need cmaes


class PeakEvaluator:
    """A cheap deterministic trial source: genomes whose first gene is above 0.75 block a joint; stops when told to."""

    def __init__(self, interrupt_after: int | None = None) -> None:
        self.calls, self.interrupt_after = 0, interrupt_after

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            if self.interrupt_after is not None and self.calls >= self.interrupt_after:
                raise KeyboardInterrupt
            self.calls += 1
            f = float(100.0 * np.exp(-4.0 * ((g - 0.7) ** 2).sum()))
            result = TrialResult(fitness=f, distance=f / 100, speed=f / 1200, joint_travel=float(g.sum()), clamped=0, period_distance=(f / 200, f / 200))
            yield Outcome.failed(Invalid.OVERLOAD, "blocked") if g[0] > 0.75 else Outcome(result)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("kind", KINDS)
def test_a_session_resumes_exactly_after_an_interruption_and_tells_failed_genomes_as_failed(tmp_path, kind):
    s = SessionSettings(morphology="nofoot", optimizer=kind, pop=4, gens=5, seed=2, max_attempts=1)
    with Journal.create(tmp_path / "whole", s) as journal:
        whole = run_session(journal, PeakEvaluator())
        failed = sum(r["failed"] for r in journal.trial_rows())
    with Journal.create(tmp_path / "cut", s) as journal, pytest.raises(KeyboardInterrupt):
        run_session(journal, PeakEvaluator(interrupt_after=10))
    with Journal.open(tmp_path / "cut") as journal:
        resumed = run_session(journal, PeakEvaluator())
        assert journal.count_trials()[0] == 20
    assert resumed.state() == whole.state()
    assert failed > 0 and sum(v is None for gen in whole.state()["told"] for v in gen) == failed  # told as failed, not as a standing robot's score


def test_evolve_on_the_twin_with_optuna_then_resume_and_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hilgait.cli import main

    out = tmp_path / "tpe"
    argv = ["evolve", "--robot", "twin", "--morphology", "nofoot", "--optimizer", "optuna-tpe", "--pop", "4", "--gens", "3",
            "--periods", "1", "--warmup", "0", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    assert "session's best (best single trial): fitness " in capsys.readouterr().out
    with Journal.open(out) as journal:
        assert journal.count_trials() == (12, 0)
        state = journal.last_state()
    assert state is not None and state[0] == 3 and state[1]["kind"] == "optuna-tpe" and len(state[1]["asked"]) == 3
    assert main(["evolve", "--resume", str(out), "--workers", "1"]) == 0  # restored by replay; finished: nothing walked again
    with Journal.open(out) as journal:
        assert journal.count_trials() == (12, 0)
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    assert "3/3 generations, on the twin, 12 valid" in capsys.readouterr().out
    assert main(["evolve", "--optimizer", "optuna-tpe", "--budget", "8", "--out", str(tmp_path / "no")]) == 2
    assert "budget: only for the bo optimizer" in capsys.readouterr().err
