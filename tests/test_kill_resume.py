"""SIGKILL a running session at random moments, resume it each time: the final optimizer state
is bit-for-bit the uninterrupted run's, no finished trial is repeated and none is lost."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from journal_probe import sigkill_after, trials_journaled

from hilgait.cli import main
from hilgait.trials.session.journal import Journal

TWIN_FLAGS = ["--robot", "twin", "--morphology", "active", "--optimizer", "ga", "--pop", "8", "--gens", "4", "--periods", "3", "--warmup", "0", "--seed", "3"]


def _hilgait(*args: str) -> list[str]:
    return [sys.executable, "-m", "hilgait", *args]


def _final_state(folder: Path) -> dict:
    with Journal.open(folder) as journal:
        return journal.last_state()


def _kill_and_resume(
    first: list[str], resume: list[str], folder: Path, kills: int, trials: int, trial_s: float, rng: np.random.Generator,
) -> int:
    """Start ``first``, SIGKILL it at a random moment, then resume with ``resume``, ``kills`` times, then let a resume finish.

    A random moment is a random point of the session's progress (once a random number of its ``trials`` are journaled,
    increasing from kill to kill, at least 3 short of the end) plus a random delay of up to a trial's wall time
    (``trial_s``, from the uncut run), so a kill lands between trials or inside one. Progress, not wall time alone: a host
    whose load changes between the runs cannot end the session before its kills."""
    after = np.sort(rng.choice(np.arange(1, trials - 2), size=kills, replace=False))
    cmd, killed = first, 0
    while True:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        if killed < kills:
            while trials_journaled(folder, None) < after[killed] and proc.poll() is None:
                time.sleep(0.01)
            time.sleep(rng.uniform(0.0, trial_s))
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                killed += 1
                cmd = resume if (folder / "journal.sqlite").exists() else first
                continue
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err.decode()
        return killed


def _timed(argv: list[str]) -> float:
    """The uninterrupted run, through the CLI in this process (a subprocess would add ~1.5 s of start-up): its wall time."""
    start = time.monotonic()
    assert main(argv) == 0
    return time.monotonic() - start


def _check_journal(folder: Path, pop: int, gens: int) -> None:
    with Journal.open(folder) as journal:
        valid = journal.valid_per_slot()
    assert len(valid) == pop * gens and all(n == 1 for n in valid.values())  # every slot once: none lost, none repeated


@pytest.mark.realtime
def test_sigkill_anywhere_then_resume_gives_the_uninterrupted_state_twin_batch(tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    took = _timed(["evolve", *TWIN_FLAGS, "--workers", "1", "--out", str(whole)])
    cut = tmp_path / "cut"
    killed = _kill_and_resume(
        _hilgait("evolve", *TWIN_FLAGS, "--workers", "1", "--out", str(cut)), _hilgait("evolve", "--resume", str(cut), "--workers", "1"),
        cut, kills=3, trials=8 * 4, trial_s=took / (8 * 4), rng=np.random.default_rng(20261213),
    )
    assert killed == 3  # three kills, each at a random moment
    assert json.dumps(_final_state(cut), sort_keys=True) == json.dumps(_final_state(whole), sort_keys=True)
    _check_journal(cut, 8, 4)


@pytest.mark.realtime
def test_sigkill_an_on_robot_session_on_the_twin_then_resume(tmp_path: Path) -> None:
    """The asyncio runner's path (rig sessions): each trial starts from the gait's pose, so resume is exact too."""
    config = tmp_path / "twin.toml"
    config.write_text('[rig]\nrobot = "twin"\nmorphology = "static"\n[session]\noptimizer = "cmaes"\npop = 4\ngens = 3\nperiods = 2\nwarmup_periods = 0\nmove_s = 0.2\nreference_every = 5\nseed = 2\n')
    whole = tmp_path / "whole"
    took = _timed(["evolve", "--config", str(config), "--no-live", "--out", str(whole)])
    cut = tmp_path / "cut"
    killed = _kill_and_resume(
        _hilgait("evolve", "--config", str(config), "--no-live", "--out", str(cut)), _hilgait("evolve", "--resume", str(cut), "--no-live"),
        cut, kills=3, trials=4 * 3, trial_s=took / (4 * 3), rng=np.random.default_rng(7),
    )
    assert killed == 3  # three kills, each at a random moment
    assert json.dumps(_final_state(cut), sort_keys=True) == json.dumps(_final_state(whole), sort_keys=True)
    _check_journal(cut, 4, 3)


def _walks(folder: Path) -> list[tuple]:
    """The valid trials as (generation, slot, genome, fitness), in (generation, slot) order."""
    with Journal.open(folder) as journal:
        return sorted((g, s, tuple(genome), r.fitness) for g, s, genome, r in journal.trial_results() if r is not None)


@pytest.mark.realtime
def test_a_bo_session_sigkilled_after_a_tell_resumes_to_the_uninterrupted_state(tmp_path: Path) -> None:
    """bo through the CLI: killed in generation 1 (after the first tell, whose fit the next ask depends on), resumed once."""
    pop, gens = 3, 5
    flags = ["--robot", "twin", "--morphology", "nofoot", "--optimizer", "bo", "--pop", str(pop), "--gens", str(gens), "--initial", str(pop),
             "--periods", "3", "--warmup", "0", "--seed", "4", "--workers", "1"]
    whole = tmp_path / "whole"
    assert main(["evolve", *flags, "--out", str(whole)]) == 0  # uninterrupted, in this process

    cut = tmp_path / "cut"
    sigkill_after(_hilgait("evolve", *flags, "--out", str(cut)), cut, generation=1, trials=1)
    with Journal.open(cut) as journal:
        told = len(journal.generations())
        state = journal.last_state()
    assert 1 <= told < gens and state is not None and state[1]["theta"] is not None  # killed after a tell with a fitted GP, before the end

    assert main(["evolve", "--resume", str(cut), "--workers", "1"]) == 0
    assert json.dumps(_final_state(cut), sort_keys=True) == json.dumps(_final_state(whole), sort_keys=True)
    assert _walks(cut) == _walks(whole)
    _check_journal(cut, pop, gens)


@pytest.mark.parametrize(
    "text, field",
    [
        ('[session]\npop = "ten"\n', "[session].pop"),
        ('[safety]\nstop_c = 80\n', "[safety].stop_c"),
        ('[rig]\nmorphology = "tripod"\n', "[rig].morphology"),
        ('[rig]\nmorphologyy = "active"\n', "unknown key 'morphologyy'"),
        ('[session\npop = 4\n', "not valid TOML"),
    ],
)
def test_a_broken_config_names_the_field_and_writes_nothing(tmp_path: Path, text: str, field: str, capsys: pytest.CaptureFixture[str]) -> None:
    """Through the CLI's main in this process (a subprocess would add ~2 s of start-up a case): an uncaught exception fails the test."""
    config = tmp_path / "rig.toml"
    config.write_text(text)
    out = tmp_path / "session"
    assert main(["evolve", "--config", str(config), "--port", "/dev/null", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err and err.count("\n") == 1, err  # one line
    assert not out.exists()
