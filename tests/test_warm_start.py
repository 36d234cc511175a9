"""``--seed-from``, end to end: generation 0 of the new session walks the earlier session's best
distinct genomes first, on the twin (GA and CMA-ES) and through a dry run, and a warm-started
session SIGKILLed in the middle of generation 0 resumes to the uninterrupted run's state."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from journal_probe import sigkill_after

from hilgait.cli import main
from hilgait.trials.session.journal import Journal

TINY = ["--periods", "1", "--warmup", "0", "--workers", "1"]


def _hilgait(*args: str) -> list[str]:
    return [sys.executable, "-m", "hilgait", *args]


def _best_distinct(folder: Path) -> list[tuple[float, ...]]:
    """The session's valid genomes, best first (ties: the earlier trial), each once."""
    with Journal.open(folder) as journal:
        walked = [(r.fitness, i, tuple(g)) for i, (_, _, g, r) in enumerate(journal.trial_results()) if r is not None]
    out: list[tuple[float, ...]] = []
    for _, _, g in sorted(walked, key=lambda w: (-w[0], w[1])):
        if g not in out:
            out.append(g)
    return out


def _fitness_of(folder: Path) -> dict[tuple[float, ...], float]:
    with Journal.open(folder) as journal:
        return {tuple(g): r.fitness for _, _, g, r in journal.trial_results() if r is not None}


@pytest.fixture(scope="module")
def earlier(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished GA session on the twin: 2 generations of 4, so the elite repeats (7 distinct genomes)."""
    folder = tmp_path_factory.mktemp("warm") / "A"
    assert main(["evolve", "--robot", "twin", "--morphology", "active", "--pop", "4", "--gens", "2", "--seed", "1", *TINY, "--out", str(folder)]) == 0
    return folder


@pytest.mark.parametrize("optimizer", ["ga", "cmaes"])
def test_seed_from_walks_the_earlier_sessions_best_distinct_genomes_first_in_generation_0(earlier: Path, tmp_path: Path, optimizer: str, capsys) -> None:
    seeds = _best_distinct(earlier)
    assert 1 < len(seeds) < 8  # fewer than the new population: the rest of generation 0 is the optimizer's own
    out = tmp_path / "B"
    argv = ["evolve", "--robot", "twin", "--optimizer", optimizer, "--pop", "8", "--gens", "1", *TINY, "--seed-from", str(earlier), "--out", str(out)]
    assert main(argv) == 0
    assert f"session folder: {out}" in capsys.readouterr().out
    with Journal.open(out) as journal:
        assert journal.settings.seed_from == str(earlier)
        assert [tuple(g) for g in journal.settings.seed_genomes] == seeds  # stored once, at creation: a resume never re-reads A
        walked = sorted((slot, tuple(g), r) for gen, slot, g, r in journal.trial_results() if gen == 0)
    assert len(walked) == 8 and all(r is not None for *_, r in walked)
    assert [g for _, g, _ in walked[: len(seeds)]] == seeds  # the seeds first, best first, unmodified
    assert all(g not in seeds for _, g, _ in walked[len(seeds) :])
    theirs = _fitness_of(earlier)
    assert [r.fitness for _, g, r in walked[: len(seeds)]] == [theirs[g] for g in seeds]  # the twin walks them as it did in A


def test_seed_from_another_morphology_or_an_empty_folder_is_one_line_and_writes_nothing(earlier: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "B"
    static = ["evolve", "--robot", "twin", "--morphology", "static", "--pop", "4", "--gens", "1", *TINY]
    assert main([*static, "--seed-from", str(earlier), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "evolved the active morphology" in err and len(err.strip().splitlines()) == 1
    assert main(["evolve", "--robot", "twin", "--pop", "4", "--gens", "1", *TINY, "--seed-from", str(tmp_path / "nothing"), "--out", str(out)]) == 2
    assert "is not a session folder" in capsys.readouterr().err
    assert not out.exists()


def test_dry_run_seeded_from_a_twin_session_walks_its_best_genomes_first(earlier: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The warm start the operator uses: the twin's best, walked first on the (virtual) rig (in process, on simulated time)."""
    out = tmp_path / "dry"
    tiny = ["--pop", "4", "--gens", "1", "--periods", "1", "--warmup", "0", "--rewalk", "0"]
    code = main(["dry-run", "--seed-from", str(earlier), *tiny, "--no-live", "--out", str(out)])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert f"session folder: {out}" in printed.out and f"hilgait report {out}" in printed.out
    seeds = _best_distinct(earlier)[:4]
    with Journal.open(out) as journal:
        assert journal.settings.robot == "dynamixel" and journal.meta("dry_run") is not None
        assert [tuple(g) for g in journal.settings.seed_genomes] == seeds
        valid = journal.valid_trials(0)
        rows = [(r["slot"], r["valid"], r["distance"], r["reason"], r["extra"]) for r in journal.trial_rows()]
    assert [tuple(valid[slot][0]) for slot in range(4)] == seeds
    assert all(valid[slot][1].distance > 0 for slot in range(4)), rows  # the twin's good gaits walk forward on the rig too


@pytest.mark.realtime
def test_a_seeded_session_killed_in_generation_0_resumes_to_the_uninterrupted_state(earlier: Path, tmp_path: Path) -> None:
    pop = 6
    flags = ["--robot", "twin", "--pop", str(pop), "--gens", "2", "--periods", "6", "--warmup", "0", "--workers", "1", "--seed-from", str(earlier)]
    whole = tmp_path / "whole"
    assert main(["evolve", *flags, "--out", str(whole)]) == 0  # uninterrupted, in this process

    cut = tmp_path / "cut"
    sigkill_after(_hilgait("evolve", *flags, "--out", str(cut)), cut, generation=0, trials=2)
    with Journal.open(cut) as journal:
        walked = journal.count_trials()[0]
        assert journal.generations() == []
    assert 2 <= walked < pop  # killed in the middle of generation 0

    hidden = earlier.with_name("A-moved")  # the warm start is in the journal: resume does not need A
    earlier.rename(hidden)
    try:
        resumed = main(["evolve", "--resume", str(cut), "--workers", "1"])
    finally:
        hidden.rename(earlier)
    assert resumed == 0
    with Journal.open(cut) as journal, Journal.open(whole) as reference:
        assert json.dumps(journal.last_state(), sort_keys=True) == json.dumps(reference.last_state(), sort_keys=True)
        assert journal.settings == reference.settings
        per_slot = journal.valid_per_slot()
    assert len(per_slot) == pop * 2 and set(per_slot.values()) == {1}  # nothing walked twice, nothing lost
