"""Bayesian optimization through the commands: on the twin, and a dry run with the twin as its prior."""

from __future__ import annotations

from pathlib import Path

import pytest

from hilgait.cli import main
from hilgait.trials.session.journal import Journal
from hilgait.trials.session.loop import PRIOR


def test_bo_on_the_twin_with_a_twin_prior(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bo"
    argv = ["evolve", "--robot", "twin", "--morphology", "nofoot", "--optimizer", "bo", "--pop", "2", "--gens", "3", "--prior", "twin",
            "--prior-candidates", "24", "--periods", "1", "--warmup", "0", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        assert len(journal.meta(PRIOR)["genomes"]) == 24
        assert journal.count_trials() == (6, 0)
        assert "genomes" not in journal.last_state()[1].get("prior", {})  # the candidate set is stored once
    assert "best fitness" in capsys.readouterr().out


def test_bo_refuses_an_impossible_budget_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bo"
    assert main(["evolve", "--optimizer", "bo", "--pop", "8", "--gens", "1", "--budget", "4", "--out", str(out)]) == 2
    assert "budget" in capsys.readouterr().err
    assert main(["evolve", "--optimizer", "ga", "--prior", "twin", "--out", str(out)]) == 2
    assert "prior: only for the bo optimizer" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.realtime
def test_a_dry_run_with_bo_and_a_twin_prior(tmp_path: Path) -> None:
    out = tmp_path / "dry"
    argv = ["dry-run", "--optimizer", "bo", "--prior", "twin", "--prior-candidates", "12", "--pop", "2", "--gens", "1", "--periods", "1",
            "--warmup", "0", "--rewalk", "0", "--no-live", "--out", str(out)]
    assert main(argv) == 0
    with Journal.open(out) as journal:
        assert journal.settings.optimizer == "bo" and journal.meta(PRIOR) is not None
        assert journal.count_trials()[0] == 2
