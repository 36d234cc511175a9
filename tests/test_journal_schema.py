"""Journals written before the schema version existed still resume exactly; a newer journal is refused by name.

tests/data/journal_v1/ holds journals written by hilgait before this change
(schema 1), cut in the middle of their last generation (as a crash would),
and the final optimizer state and generation statistics the uninterrupted
old run reached. Resuming them with today's code must reach the same.

The fixtures were made on another machine: the trials resumed here walk the
twin through PyBullet, whose floats differ in their last bits across CPUs and
package versions, so fitness values and everything computed from them
(generation statistics, a CMA-ES state's told fitnesses) are compared within
``REL`` (``same_json``); integers, strings and the random generators' states
exactly.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from hilgait.cli import main
from hilgait.trial.outcome import Invalid
from hilgait.trials.session.journal import SCHEMA_VERSION, Journal, JournalError

DATA = Path(__file__).parent / "data" / "journal_v1"
# The trials after the cut are walked again here. Seen: 1.6e-15 relative across two CPUs (81.64410004204034 vs ...021),
# and 4e-5 where another pycma asked a genome 7e-13 away (contact dynamics amplify a last bit over a trial). A broken
# resume (another genome walked, a slot's trial lost or repeated, the wrong state restored) moves these by percent.
REL = 1e-3


def same_json(got: Any, want: Any, where: str = "") -> None:
    """``got`` equals ``want`` with floats within ``REL`` (ints, strings, bools, None and the structure exactly)."""
    if isinstance(want, float) or isinstance(got, float):
        assert isinstance(got, (int, float)) and not isinstance(got, bool), f"{where}: {got!r} is not a number like {want!r}"
        assert got == pytest.approx(want, rel=REL, abs=1e-9), f"{where}: {got!r} != {want!r}"
    elif isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), f"{where}: keys {sorted(got)} != {sorted(want)}"
        for key in want:
            same_json(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: {len(got)} items != {len(want)}"
        for i, (a, b) in enumerate(zip(got, want)):
            same_json(a, b, f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def _copy(name: str, tmp_path: Path) -> tuple[Path, dict]:
    folder = tmp_path / name
    shutil.copytree(DATA / name, folder)
    expected = json.loads((folder / "expected.json").read_text())
    return folder, expected


@pytest.mark.parametrize("name", ["twin", "rig"])
def test_a_schema_1_journal_resumes_to_the_old_runs_final_state(tmp_path: Path, name: str) -> None:
    folder, expected = _copy(name, tmp_path)
    argv = ["evolve", "--resume", str(folder), "--workers", "1"] if name == "twin" else ["evolve", "--resume", str(folder), "--no-live"]
    assert main(argv) == 0
    with Journal.open(folder) as journal:
        same_json(journal.last_state()[1], expected["final_state"], "final_state")
        got = [[g["generation"], g["best"], g["mean"]] for g in journal.generations()]
    same_json(got, expected["generations"], "generations")
    assert int(sqlite3.connect(folder / "journal.sqlite").execute("PRAGMA user_version").fetchone()[0]) == SCHEMA_VERSION


def test_upgrading_a_rig_journal_moves_its_session_settings_into_the_one_schema(tmp_path: Path) -> None:
    folder, _ = _copy("rig", tmp_path)
    old_config = json.loads(sqlite3.connect(folder / "journal.sqlite").execute("SELECT json FROM meta WHERE key = 'config'").fetchone()[0])
    with Journal.open(folder) as journal:
        s = journal.settings
        stored = journal.meta("config")
    assert (s.robot, s.morphology, s.optimizer, s.pop, s.reference_every) == ("twin", "static", "cmaes", 4, 5)
    assert s.move_s == old_config["session"]["move_s"] and s.max_attempts == old_config["session"]["max_attempts"]
    assert set(stored) == {"rig", "safety"} and "morphology" not in stored["rig"]  # stored once, in the settings


def test_invalid_kinds_of_schema_1_reasons() -> None:
    assert Invalid.from_label("overload: servo 2 held its torque limit") is Invalid.OVERLOAD
    assert Invalid.from_label("control loop overrun: 4.0 s of scored walking took 6.1 s") is Invalid.OVERRUN
    assert Invalid.from_label("paused by the operator") is Invalid.PAUSED
    assert Invalid.from_label("servo 3 above 70 C") is Invalid.ERROR


def test_a_journal_newer_than_this_hilgait_is_refused_naming_both_versions(tmp_path: Path) -> None:
    folder, _ = _copy("twin", tmp_path)
    with Journal.open(folder):
        pass
    db = sqlite3.connect(folder / "journal.sqlite")
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 7}")
    db.commit()
    db.close()
    with pytest.raises(JournalError, match=f"schema version {SCHEMA_VERSION + 7}; this hilgait reads versions up to {SCHEMA_VERSION}"):
        Journal.open(folder)
