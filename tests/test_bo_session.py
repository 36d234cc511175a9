"""Bayesian optimization through the commands: on the twin, and a dry run with the twin as its prior."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from hilgait.cli import main
from hilgait.gait.genome import genome_length
from hilgait.morphology import morphology
from hilgait.optimizer import BayesOpt
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.result import TrialResult
from hilgait.trials.app.report import write_report
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import PRIOR, last_optimizer, run_session
from hilgait.trials.session.rewalk import CANDIDATES, candidates, model_best
from hilgait.trials.session.settings import SessionSettings


def walk(fitness: float) -> Outcome:
    return Outcome(TrialResult(fitness=fitness, distance=fitness / 100, speed=fitness / 1200, joint_travel=1.0, clamped=0, period_distance=(0.0, 0.0)))


class LuckyPeak:
    """A noisy peak (sd 5 on a height of 100) whose ``lucky``-th walk gets +80: the luckiest walk, not the best gait."""

    def __init__(self, lucky: int) -> None:
        self.rng, self.calls, self.lucky = np.random.default_rng(0), 0, lucky

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            self.calls += 1
            yield walk(true_fitness(g) + 5.0 * self.rng.standard_normal() + (80.0 if self.calls == self.lucky else 0.0))

    def close(self) -> None:
        pass


def true_fitness(x: Sequence[float]) -> float:
    return float(100.0 * np.exp(-4.0 * ((np.asarray(x) - 0.7) ** 2).sum()))


def test_bo_on_the_twin_with_a_twin_prior(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bo"
    argv = ["evolve", "--robot", "twin", "--morphology", "nofoot", "--optimizer", "bo", "--pop", "2", "--gens", "3", "--prior", "twin",
            "--prior-candidates", "24", "--periods", "1", "--warmup", "0", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        assert len(journal.meta(PRIOR)["genomes"]) == 24
        assert journal.count_trials() == (6, 0)
        assert "genomes" not in journal.last_state()[1].get("prior", {})  # the candidate set is stored once
        top = model_best(last_optimizer(journal))
        _, summary = write_report(journal)
    printed = capsys.readouterr().out
    assert top is not None
    best_line = f"session's best (GP posterior mean): fitness {top.mean:.2f} expected; "  # one best: the model's, not the luckiest trial
    play = f"walk it: hilgait play --morphology nofoot --genome {','.join(f'{g:.4f}' for g in top.genome)}"
    assert best_line in printed and play in printed
    assert best_line in summary and play in summary  # the report says the same
    assert "twin's prior: weight " in summary and "(learned; 1 = as the twin predicts, 0 = not used), Spearman rho " in summary
    best = json.loads((out / "best.json").read_text())
    assert best["rule"] == "GP posterior mean" and best["genome"] == list(top.genome) and best["fitness"] == pytest.approx(top.mean, rel=1e-9)
    assert best["play"].endswith(play.split("walk it: ")[1]) and "fitness" in best["best_single_trial"]


def test_bo_refuses_an_impossible_budget_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bo"
    assert main(["evolve", "--optimizer", "bo", "--pop", "8", "--gens", "1", "--budget", "4", "--out", str(out)]) == 2
    assert "budget" in capsys.readouterr().err
    assert main(["evolve", "--optimizer", "ga", "--prior", "twin", "--out", str(out)]) == 2
    assert "prior: only for the bo optimizer" in capsys.readouterr().err
    assert not out.exists()


def test_a_dry_run_with_bo_and_a_twin_prior(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "dry"
    argv = ["dry-run", "--optimizer", "bo", "--prior", "twin", "--prior-candidates", "12", "--pop", "2", "--gens", "1", "--periods", "1",
            "--warmup", "0", "--rewalk", "0", "--no-live", "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        assert journal.settings.optimizer == "bo" and journal.meta(PRIOR) is not None
        assert journal.count_trials()[0] == 2
    assert "twin's prior: weight " in capsys.readouterr().out  # the plain log's line after each generation (the live view's cell)


def test_rewalk_candidates_of_a_bo_session_are_the_posterior_mean_best_not_the_luckiest_walk(tmp_path: Path) -> None:
    """Two tight clusters of genomes: A walks 20 +/- 0.5 every time; B walks 0 four times and 50 once (luck)."""
    s = SessionSettings(morphology="nofoot", optimizer="bo", pop=10, gens=1, seed=1, rewalk=1, rewalk_top=2)
    n = genome_length(morphology("nofoot"))
    jitter = 0.001 * np.random.default_rng(0).standard_normal((10, n))  # far closer than the GP's shortest length scale (0.02)
    genomes = np.clip(np.vstack([np.full((5, n), 0.3), np.full((5, n), 0.7)]) + jitter, 0.0, 1.0)
    fitness = np.array([20.0, 20.5, 19.5, 20.3, 19.7, 0.0, 0.0, 50.0, 0.0, 0.0])
    opt = BayesOpt(n, np.random.default_rng(1), pop=10, generations=1, initial=10)
    opt.inject(genomes)
    opt.tell(opt.ask(), fitness)
    with Journal.create(tmp_path / "s", s) as journal:
        for slot, (g, f) in enumerate(zip(genomes, fitness)):
            journal.add_trial(0, slot, g, walk(float(f)))
        by_walks = candidates(journal, 2)  # ga, cmaes and random: the mean over each genome's walks
        by_model = candidates(journal, 2, opt)
    luckiest = tuple(genomes[7])
    assert by_walks[0] == luckiest
    assert luckiest not in by_model and by_model == [tuple(genomes[i]) for i in _top_by(opt, genomes, 2)]
    assert by_model[0] == tuple(opt.best()[0])
    assert all(np.linalg.norm(np.array(g) - 0.3) < 0.02 for g in by_model)  # both from cluster A


def _top_by(opt: BayesOpt, genomes: np.ndarray, k: int) -> list[int]:
    mean, _ = opt.predict(genomes)
    return [int(i) for i in np.argsort(-mean, kind="stable")[:k]]


def test_a_bo_session_rewalks_its_posterior_best_and_a_resumed_phase_the_same_genomes(tmp_path: Path) -> None:
    s = SessionSettings(morphology="nofoot", optimizer="bo", pop=3, gens=4, seed=0, rewalk=1, rewalk_top=2)
    with Journal.create(tmp_path / "s", s) as journal:
        opt = run_session(journal, LuckyPeak(lucky=2))
        chosen = [tuple(g) for g in journal.meta(CANDIDATES)]
        luckiest = journal.best()
        walked = [tuple(g) for _, _, g, r in journal.trial_results() if r is not None]
        assert candidates(journal, 2, last_optimizer(journal)) == chosen  # what a resume after the last tell would fix
    assert luckiest is not None and luckiest["fitness"] > 80.0
    assert tuple(luckiest["genome"]) not in chosen  # the lucky walk is not re-walked as the best
    top = model_best(opt)
    assert top is not None and chosen[0] == top.genome
    distinct = np.array(list(dict.fromkeys(walked)))
    assert chosen == [tuple(distinct[i]) for i in _top_by(opt, distinct, 2)]
    assert true_fitness(chosen[0]) > true_fitness(luckiest["genome"])  # and it is the better gait


class Stopped(Exception):
    """The test's crash: the session stops mid-generation (a power cut)."""


class CheckingRig:
    """A rig-like evaluator, as ``RigEvaluator`` journals its checks: the reference gait every 3 trials (the third
    one invalid), and ``elite`` walks the best trial again after each generation (once). Walks are a deterministic
    function of the genome (so a resumed session walks what the first would have); the reference drifts."""

    def __init__(self, journal: Journal, stop_after: int | None = None) -> None:
        self.journal, self.stop_after, self.walks, self.generation = journal, stop_after, 0, 0
        self.reference = np.full(genome_length(morphology("nofoot")), 0.5)

    def evaluate(self, genomes: Sequence[np.ndarray]) -> Iterator[Outcome]:
        for g in genomes:
            if self.journal.trials_since("reference") >= 3:
                refs = len(self.journal.checks("reference"))
                outcome = Outcome.failed(Invalid.TRACKING_LOST, "test") if refs == 2 else walk(40.0 + 2.0 * refs)
                self.journal.add_check(self.generation, "reference", self.reference, outcome)
            self.walks += 1
            if self.stop_after is not None and self.walks > self.stop_after:
                raise Stopped
            yield walk(true_fitness(g) + 5.0 * math.sin(1e3 * float(np.sum(g))))

    def elite(self, g: int, stats: dict[str, float]) -> None:
        self.generation = g + 1
        best = self.journal.best()
        if best is None or any(c["generation"] == g for c in self.journal.checks("elite")):
            return
        self.journal.add_check(g, "elite", np.array(best["genome"]), walk(true_fitness(best["genome"]) + 1.0))

    def close(self) -> None:
        pass


def test_a_bo_session_observes_its_elite_and_reference_checks_and_resumes_them_exactly(tmp_path: Path) -> None:
    s = SessionSettings(morphology="nofoot", optimizer="bo", pop=3, gens=4, seed=0, rewalk=0)
    with Journal.create(tmp_path / "whole", s) as journal:
        rig = CheckingRig(journal)
        opt = run_session(journal, rig, on_generation=rig.elite)
        checks = journal.checks()
        final = journal.last_state()[1]
    assert isinstance(opt, BayesOpt)
    valid = [c for c in checks if c["valid"]]
    assert len(checks) == 7 and len(valid) == 6  # 3 references (one invalid) and 4 elites
    told = valid[:-1]  # the last generation's elite walks after the last tell: not observed
    assert opt.observed == len(told) == len(final["y_seen"]) and final["seen_told"] == len(told)
    assert final["y_seen"] == [c["fitness"] for c in told] and final["seen_in_fit"] == [c["kind"] == "elite" for c in told]
    assert opt.trials == 12 and len(opt.y) == 12  # the checks do not spend the budget
    with Journal.create(tmp_path / "cut", s) as journal:  # the same session, stopped twice mid-generation and resumed
        for stop_after in (4, 5, None):
            rig = CheckingRig(journal, stop_after)
            rig.generation = len(journal.generations())
            try:
                resumed = run_session(journal, rig, on_generation=rig.elite)
            except Stopped:
                continue
        assert journal.last_state()[1] == final
    assert np.array_equal(resumed.ask(), opt.ask())
