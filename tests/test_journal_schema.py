"""Journals written before the schema version existed still resume exactly; a newer journal is refused by name.

tests/data/journal_v1/ holds journals written by hilgait before this change
(schema 1), cut in the middle of their last generation (as a crash would),
and the final optimizer state and generation statistics the uninterrupted
old run reached. Resuming them with today's code must reach the same.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from hilgait.cli import main
from hilgait.trials.session.journal import SCHEMA_VERSION, Journal, JournalError
from hilgait.trials.trial.outcome import Invalid

DATA = Path(__file__).parent / "data" / "journal_v1"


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
        assert journal.last_state()[1] == expected["final_state"]
        got = [[g["generation"], g["best"], g["mean"]] for g in journal.generations()]
    assert got == expected["generations"]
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
