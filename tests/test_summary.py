"""One best and every walk counted: what a session's summary, report and best.json say.

The rule (``session_best``): a bo session's best GP posterior mean; otherwise the
candidate with the best re-walked mean once the re-walk phase has run, else the
best single trial. Invalid walks count wherever walks are counted, checks and
re-walks included.
"""

from __future__ import annotations

import json

import numpy as np

from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.result import TrialResult
from hilgait.trials.app.compare.sessions import read_session
from hilgait.trials.app.export import export_session
from hilgait.trials.app.report import write_report
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import run_session
from hilgait.trials.session.rewalk import REWALK, session_best
from hilgait.trials.session.settings import SessionSettings
from tests.test_session import PeakEvaluator


def result(fitness: float, speed: float) -> TrialResult:
    return TrialResult(fitness=fitness, distance=speed * 10, speed=speed, joint_travel=1.0, clamped=0, period_distance=(speed * 5, speed * 5))


def session(tmp_path, optimizer: str = "random", rewalk: int = 0) -> Journal:
    s = SessionSettings(morphology="static", optimizer=optimizer, pop=4, gens=2, seed=3, rewalk=rewalk, rewalk_top=2)
    journal = Journal.create(tmp_path / "s", s)
    run_session(journal, PeakEvaluator())
    return journal


def test_without_re_walks_the_best_is_the_best_single_trial_with_its_one_walk(tmp_path):
    with session(tmp_path) as journal:
        best, single = session_best(journal, None), journal.best()
        assert best is not None and single is not None
        assert best.rule == "best single trial" and list(best.genome) == single["genome"] and best.expected_fitness == single["fitness"]
        assert best.evidence() == f"1 walk: {single['speed']:.3f} m/s"  # no "+/- nan", no "1 walks"


def test_re_walks_decide_the_best_and_best_json_says_so(tmp_path):
    with session(tmp_path) as journal:
        ranked = sorted(journal.trial_rows(), key=lambda r: -r["fitness"])
        lucky, steady = (np.array(journal.genomes([r["id"]]), dtype=float)[0] for r in ranked[:2])
        # the luckiest trial re-walks badly, the runner-up well: the runner-up is the session's best
        journal.put_meta("rewalk_candidates", [lucky.tolist(), steady.tolist()])
        for genome, f in ((lucky, 10.0), (lucky, 12.0), (steady, 90.0), (steady, 94.0)):
            journal.add_check(2, REWALK, genome, Outcome(result(f, f / 100)))
        best = session_best(journal, None)
        assert best is not None and best.rule == "best re-walked mean" and best.genome == tuple(steady)
        assert best.expected_fitness == 92.0
        assert best.evidence().startswith("3 walks: ")  # its population trial and its two re-walks
        export_session(journal)
        doc = json.loads((journal.folder / "best.json").read_text())
        assert doc["rule"] == "best re-walked mean" and doc["genome"] == steady.tolist() and doc["fitness"] == 92.0 and doc["walks"] == 3
        assert doc["play"] == "hilgait play --morphology static --genome " + ",".join(f"{g:.4f}" for g in steady)
        assert doc["best_single_trial"]["genome"] == lucky.tolist()  # the luckiest walk, labelled for what it is
        _, text = write_report(journal)
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("session's best (best re-walked mean): fitness 92.00 expected; 3 walks: "))
    assert lines[at + 2].strip() == f"walk it: {doc['play']}"
    assert any(line.startswith("best single trial (the luckiest walk): ") for line in lines)
    assert any(line.startswith("re-walked candidate 1: 0.920 +/- 0.028 m/s, fitness 92.00 (2 walks)") for line in lines)
    compared = read_session(journal.folder).best  # compare walks the same best: the one best.json names
    assert compared.genome == tuple(doc["genome"]) and list(compared.fitness) == [90.0, 94.0]


def test_invalid_checks_and_re_walks_count_in_the_report(tmp_path):
    with session(tmp_path) as journal:
        genome = np.array(journal.genomes([1])[0], dtype=float)
        journal.add_check(2, REWALK, genome, Outcome.failed(Invalid.OVERHEAT, "servo 3 above 70 C"))
        journal.add_check(2, REWALK, genome, Outcome.failed(Invalid.OVERRUN, "the host could not keep the tick"))
        journal.add_check(2, REWALK, genome, Outcome(result(50.0, 0.5)))
        _, text = write_report(journal)
    lines = text.splitlines()
    assert "8 valid and 0 invalid trials; 1 valid and 2 invalid checks and re-walks" in lines[0]
    assert lines[1].startswith("invalid-walk rate 9.1 % of 11 walks")  # the overheat, 1 of 11; the overrun is the host's, not the gait's
    assert "not counting 1 that say nothing about the gait" in lines[1]
    assert "invalid walks: 1 control loop overrun, 1 overheat" in lines
