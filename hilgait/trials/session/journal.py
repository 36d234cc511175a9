"""A crash-safe session journal: one SQLite file (WAL, synchronous=FULL) in the session folder.

Tables:
- ``settings``: the session settings as one JSON document;
- ``trials``: every attempt (id = attempt order), with its generation, slot
  (index in the generation), genome, all ``TrialResult`` fields, ``valid`` and
  ``reason``; at most one valid trial per (generation, slot);
- ``generations``: statistics of each finished generation;
- ``states``: the optimizer's JSON state after every ``tell`` (row g = state
  with g generations told; row 0 = the initial state);
- ``batches``: each generation's genomes as the optimizer asked them, written
  before the first of its trials (what resume walks and tells, on any machine);
- ``meta``: named JSON documents beside the settings (an on-robot session's
  rig config and calibration);
- ``checks``: on-robot trials outside the population: the elite re-walked
  once per generation and the reference gait now and then, to see drift
  (battery, wear, heat). bo is told them at its next tell (``loop.observe_checks``);
  the other optimizers never see them, nor any optimizer the final re-walks.

Trials and checks carry an ``extra`` JSON object: what the on-robot runner
measured besides the score (distance uncertainty, peak temperature, lowest
voltage, control-tick lateness, the twin's predicted speed), and an invalid one its ``Invalid`` kind
(column ``invalid``) beside the free-text ``reason``. A trial's per-tick log
(``Outcome.log``) is a sidecar file beside the journal, ``logs/trial-<id>.npz``
(``logs/check-<id>.npz`` for checks), named in ``extra["log"]``: the journal
stays small, its queries as fast (benchmarks/journal_queries.py).

Schema versions (SQLite's ``user_version``): 1 = the first (no ``invalid``
column; the settings lacked the rig-only session settings, kept in the
stored config); 2 = no ``batches``; 3 = no ``rig`` and ``calibration`` columns;
4 = this one: every trial and check names the rig that walked it and that rig's
calibration digest (sha256 of its calibration file's text), NULL for a session
on one rig, whose rig is the session's own (``meta["calibration"]``). Older
journals are upgraded in place when opened, in one transaction (their
generations have no batch: see the resume rule); a journal newer than this
hilgait is refused.

A generation's statistics and the state after its ``tell`` are written in one
transaction, so "generation g finished" and "state g + 1 stored" are the same
fact. Resume rule: restore the optimizer from the last stored state, ask()
again and hand it the generation's journaled batch (``Optimizer.adopt``: the
journal wins over a recomputed ask, which another CPU may compute in other
last bits), reuse the valid trials of that generation already journaled,
evaluate only the missing slots. Nothing is pickled; ``export`` writes the
human-readable files.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import sqlite3
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.errors import UserError
from hilgait.trial.log import TrialRecord, save_npz
from hilgait.trial.outcome import Invalid, Outcome
from hilgait.trial.result import TrialResult
from hilgait.trials.session.settings import SessionSettings, SettingsError, setting_names

JOURNAL = "journal.sqlite"
SCHEMA_VERSION = 4
RIG, RIG_CALIBRATION = "rig", "rig_calibration"  # an outcome's extra keys naming who walked it (a fleet's rig), stored in columns
RESULT_FIELDS = ("fitness", "distance", "speed", "joint_travel", "clamped", "period_distance")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS settings (id INTEGER PRIMARY KEY CHECK (id = 0), json TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY AUTOINCREMENT, generation INTEGER NOT NULL, slot INTEGER NOT NULL,
    genome TEXT NOT NULL, fitness REAL, distance REAL, speed REAL, joint_travel REAL, clamped INTEGER,
    period_distance TEXT, valid INTEGER NOT NULL, reason TEXT, wall_time REAL NOT NULL, extra TEXT, invalid TEXT,
    failed INTEGER NOT NULL DEFAULT 0, rig TEXT, calibration TEXT);
CREATE UNIQUE INDEX IF NOT EXISTS one_valid_trial ON trials (generation, slot) WHERE valid = 1;
CREATE TABLE IF NOT EXISTS generations (
    generation INTEGER PRIMARY KEY, n INTEGER NOT NULL, best REAL NOT NULL, mean REAL NOT NULL, std REAL NOT NULL,
    min REAL NOT NULL, median REAL NOT NULL, best_slot INTEGER NOT NULL, wall_time REAL NOT NULL);
CREATE TABLE IF NOT EXISTS states (generation INTEGER PRIMARY KEY, json TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS batches (generation INTEGER PRIMARY KEY, genomes TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, json TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS checks (
    id INTEGER PRIMARY KEY AUTOINCREMENT, generation INTEGER NOT NULL, kind TEXT NOT NULL, after_trial INTEGER NOT NULL,
    genome TEXT NOT NULL, fitness REAL, distance REAL, speed REAL, valid INTEGER NOT NULL, reason TEXT,
    wall_time REAL NOT NULL, extra TEXT, invalid TEXT, rig TEXT, calibration TEXT);
"""


class JournalError(UserError):
    """The journal is missing, from another program, too new, or inconsistent."""


def session_folder(out: Path | None, s: SessionSettings, kind: str) -> Path:
    """``out``, else ``logs/<time>-<kind>-<morphology>-<optimizer>-s<seed>`` (kind: twin, dynamixel, dryrun, demo): one formula."""
    return out or Path("logs") / f"{time.strftime('%Y%m%d-%H%M%S')}-{kind}-{s.morphology}-{s.optimizer}-s{s.seed}"


def check_new_folder(folder: Path) -> None:
    """Refuse, before anything is written, a folder that cannot take a new session: one that holds a session,
    a path that is a file (or under one), or one this user cannot create."""
    if (folder / JOURNAL).exists():
        raise JournalError(f"{folder} already holds a session", f"continue it with  hilgait evolve --resume {folder}, or choose another --out")
    if folder.exists() and not folder.is_dir():
        raise JournalError(f"--out {folder}: that is a file, not a folder", "give a folder for the session (it is created if missing)")
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        what = "a file" if existing.exists() and not existing.is_dir() else "not writable" if existing.exists() else "missing"
        raise JournalError(f"--out {folder}: cannot make the session folder there ({existing} is {what})", "give a folder you may write to")


def generation_stats(fitness: np.ndarray) -> dict[str, float]:
    """mean, std (population, ddof=0), best, min and median of one generation's fitness."""
    f = np.asarray(fitness, dtype=float)
    return {
        "n": len(f), "best": float(f.max()), "mean": float(f.mean()), "std": float(f.std()), "min": float(f.min()), "median": float(np.median(f)),
        "best_slot": int(np.argmax(f)),
    }


class Journal:
    """The session's SQLite journal; ``Journal.create`` for a new session, ``Journal.open`` to resume.

    ``settings`` is the session's ``SessionSettings``, read once when the journal opens.
    A context manager: ``with Journal.open(folder) as journal: ...`` closes it.
    """

    def __init__(self, folder: Path, conn: sqlite3.Connection) -> None:
        self.folder, self._db = folder, conn
        self.settings = self._read_settings()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @classmethod
    def create(cls, folder: str | Path, settings: SessionSettings, meta: dict[str, Any] | None = None) -> Journal:
        """A new journal holding ``settings`` (and ``meta``), created atomically.

        It is written under a temporary name and renamed into place, so a kill at
        any moment leaves either no journal or a complete one, never one without
        its settings.
        """
        folder = Path(folder)
        check_new_folder(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # a race with check_new_folder, or a file system that refuses (read-only, full)
            raise JournalError(f"--out {folder}: cannot make the session folder ({exc.strerror})", "give a folder you may write to") from None
        tmp = folder / (JOURNAL + ".new")
        for stale in (tmp, Path(f"{tmp}-wal"), Path(f"{tmp}-shm")):
            stale.unlink(missing_ok=True)  # left by a create that was killed
        db = cls._connect(tmp)
        with db:
            db.execute("INSERT INTO settings (id, json) VALUES (0, ?)", (json.dumps(settings.to_dict(), sort_keys=True),))
            for key, value in (meta or {}).items():
                db.execute("INSERT INTO meta (key, json) VALUES (?, ?)", (key, json.dumps(value, sort_keys=True)))
        db.close()  # checkpoints the WAL into the file
        os.replace(tmp, folder / JOURNAL)
        dir_fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dir_fd)  # the rename itself survives a power cut
        finally:
            os.close(dir_fd)
        return cls(folder, cls._connect(folder / JOURNAL))

    @classmethod
    def open(cls, folder: str | Path) -> Journal:
        folder = Path(folder)
        if not (folder / JOURNAL).is_file():
            why = "is a file" if folder.is_file() else "does not exist" if not folder.exists() else f"holds no {JOURNAL}"
            raise JournalError(f"{folder} is not a session folder: it {why}", "give a session's folder, e.g. one in logs/ (it holds journal.sqlite)")
        return cls(folder, cls._connect(folder / JOURNAL))

    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        try:
            db = sqlite3.connect(path, isolation_level="DEFERRED")
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
            version = _schema_version(db)
            if version > SCHEMA_VERSION:
                raise JournalError(
                    f"{path} is a journal of schema version {version}; this hilgait reads versions up to {SCHEMA_VERSION}",
                    "open it with the newer hilgait that wrote it (pip install -U hilgait)",
                )
            if version == 1:
                _upgrade_from_1(db)
            else:
                db.executescript(_SCHEMA)
                _add_missing_columns(db)  # a journal of an early build of schema 2
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        except sqlite3.DatabaseError as exc:
            raise JournalError(f"{path} is not a usable SQLite journal: {exc}") from None
        return db

    def close(self) -> None:
        self._db.close()

    def _read_settings(self) -> SessionSettings:
        rows = self._db.execute("SELECT json FROM settings").fetchall()
        if len(rows) != 1:
            raise JournalError(f"{self.folder / JOURNAL} has no settings: not a hilgait session journal")
        try:
            return SessionSettings.from_dict(json.loads(rows[0][0]), f"{self.folder / JOURNAL}")
        except SettingsError as exc:
            raise JournalError(str(exc)) from None

    def add_trial(self, generation: int, slot: int, genome: np.ndarray, outcome: Outcome, failed: bool = False) -> None:
        """Record one attempt (committed before returning: a crash loses at most the trial running).

        ``failed``: the slot's final row for a genome that kept failing for reasons of its own,
        scored as a standing robot (``standing_result``); it counts as the slot's valid trial.
        """
        result = outcome.result if outcome.valid else None
        outcome, rig, digest = _attributed(outcome)
        values: list[Any] = [None] * len(RESULT_FIELDS)
        if result is not None:
            values = [getattr(result, k) for k in RESULT_FIELDS]
            values[-1] = json.dumps(list(values[-1]))
        with self._db:
            cur = self._db.execute(
                "INSERT INTO trials (generation, slot, genome, fitness, distance, speed, joint_travel, clamped, period_distance, valid, reason, wall_time,"
                " extra, invalid, failed, rig, calibration) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    generation, slot, _genome_json(genome), *values, int(outcome.valid), outcome.reason, time.time(), _json_or_none(outcome.extra),
                    _kind(outcome), int(failed), rig, digest,
                ),
            )
            self._save_log("trials", cur.lastrowid, outcome, genome, {"generation": generation, "slot": slot, **({RIG: rig} if rig else {})})

    def put_meta(self, key: str, value: Any) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO meta (key, json) VALUES (?, ?)", (key, json.dumps(value, sort_keys=True)))

    def meta(self, key: str) -> Any:
        row = self._db.execute("SELECT json FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def add_check(self, generation: int, kind: str, genome: np.ndarray, outcome: Outcome) -> None:
        """Record an elite, reference or re-walk trial (not part of the population; bo observes elite and reference walks)."""
        last = self._db.execute("SELECT coalesce(max(id), 0) FROM trials").fetchone()[0]
        outcome, rig, digest = _attributed(outcome)
        r = outcome.result if outcome.valid else None
        fit, dist, speed = (None, None, None) if r is None else (r.fitness, r.distance, r.speed)
        with self._db:
            cur = self._db.execute(
                "INSERT INTO checks (generation, kind, after_trial, genome, fitness, distance, speed, valid, reason, wall_time, extra, invalid,"
                " rig, calibration) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    generation, kind, last, _genome_json(genome), fit, dist, speed, int(outcome.valid), outcome.reason, time.time(),
                    _json_or_none(outcome.extra), _kind(outcome), rig, digest,
                ),
            )
            self._save_log("checks", cur.lastrowid, outcome, genome, {"generation": generation, "kind": kind, **({RIG: rig} if rig else {})})

    def _save_log(self, table: str, row_id: int | None, outcome: Outcome, genome: np.ndarray, where: dict[str, Any]) -> None:
        """Write the attempt's per-tick log beside the journal and name it in the row's ``extra`` (same transaction).

        A log that cannot be written (a full disk) is noted in ``extra["log_error"]``: the trial itself is kept.
        """
        record = outcome.log
        if record is None or row_id is None or record.ticks == 0:
            return
        name = f"logs/{'trial' if table == 'trials' else 'check'}-{row_id}.npz"
        extra = dict(outcome.extra or {})
        try:
            extra["log_bytes"] = save_npz(self._log_context(record, table, row_id, outcome, genome, where), self.folder / name)
            extra["log"] = name
        except OSError as exc:
            extra["log_error"] = f"{name}: {exc}"
        self._db.execute(f"UPDATE {table} SET extra = ? WHERE id = ?", (json.dumps(extra, allow_nan=True), row_id))

    def _log_context(self, record: TrialRecord, table: str, row_id: int, outcome: Outcome, genome: np.ndarray, where: dict[str, Any]) -> TrialRecord:
        """The log with what the journal knows: its result, where it came from, the calibration's digest, the session."""
        r = outcome.result if outcome.valid else None
        calibration = self.meta("calibration") or ""
        robot = "dry run" if self.meta("dry_run") is not None else self.settings.robot
        return record.with_header(
            genome=np.asarray(genome, dtype=float).tolist(), valid=outcome.valid, reason=outcome.reason,
            result=None if r is None else r.to_dict(), extra={k: v for k, v in (outcome.extra or {}).items() if isinstance(v, (int, float, str))},
            calibration_sha256=hashlib.sha256(calibration.encode()).hexdigest() if calibration else None,
            source={"robot": robot, **(record.header.get("source") or {}), "session": str(self.folder), "table": table, "id": row_id, **where},
        )

    def log_paths(self, valid_only: bool = True) -> list[Path]:
        """The sidecar logs of the journaled trials and checks, in attempt order (trials first), that exist."""
        out = []
        for table in ("trials", "checks"):
            where = " WHERE valid = 1" if valid_only else ""
            for (extra,) in self._db.execute(f"SELECT extra FROM {table}{where} ORDER BY id").fetchall():
                name = json.loads(extra).get("log") if extra else None
                if name and (self.folder / name).is_file():
                    out.append(self.folder / name)
        return out

    def checks(self, kind: str | None = None) -> list[dict[str, Any]]:
        cols = (
            "id", "generation", "kind", "after_trial", "genome", "fitness", "distance", "speed", "valid", "reason", "wall_time", "extra", "invalid", "rig",
            "calibration",
        )
        where, args = ("WHERE kind = ?", (kind,)) if kind else ("", ())
        rows = self._db.execute(f"SELECT {', '.join(cols)} FROM checks {where} ORDER BY id", args).fetchall()
        out = []
        for r in rows:
            d = dict(zip(cols, r))
            d["genome"], d["extra"] = json.loads(d["genome"]), json.loads(d["extra"]) if d["extra"] else {}
            d["invalid"] = Invalid(d["invalid"]) if d["invalid"] else None
            out.append(d)
        return out

    def trials_since(self, kind: str, rig: str | None = None) -> int:
        """Trial attempts journaled since the last check of ``kind`` (all of them if there was none); with ``rig``, that
        rig's attempts since its own last check of ``kind``."""
        if rig is None:
            last = self._db.execute("SELECT coalesce(max(after_trial), 0) FROM checks WHERE kind = ?", (kind,)).fetchone()[0]
            return int(self._db.execute("SELECT count(*) FROM trials WHERE id > ?", (last,)).fetchone()[0])
        last = self._db.execute("SELECT coalesce(max(after_trial), 0) FROM checks WHERE kind = ? AND rig = ?", (kind, rig)).fetchone()[0]
        return int(self._db.execute("SELECT count(*) FROM trials WHERE id > ? AND rig = ?", (last, rig)).fetchone()[0])

    def rigs(self) -> list[str]:
        """The rigs named in the journal's trials and checks (a fleet session's), sorted; empty for a one-rig session."""
        rows = self._db.execute("SELECT rig FROM trials WHERE rig IS NOT NULL UNION SELECT rig FROM checks WHERE rig IS NOT NULL").fetchall()
        return sorted(r[0] for r in rows)

    def genomes(self, trial_ids: list[int]) -> list[list[float]]:
        """The genomes of the given trial ids, in that order."""
        marks = ",".join("?" * len(trial_ids))
        rows = dict(self._db.execute(f"SELECT id, genome FROM trials WHERE id IN ({marks})", trial_ids).fetchall()) if trial_ids else {}
        return [json.loads(rows[i]) for i in trial_ids]

    def trial_rows(self) -> list[dict[str, Any]]:
        """Every attempt in order, with its extra measurements and its ``Invalid`` kind (None when valid), for reports."""
        cols = ("id", "generation", "slot", "valid", "failed", "reason", "fitness", "distance", "speed", "wall_time", "rig", "calibration", "invalid", "extra")
        rows = self._db.execute(f"SELECT {', '.join(cols)} FROM trials ORDER BY id").fetchall()
        return [
            {**dict(zip(cols, r)), "failed": bool(r[4]), "invalid": Invalid(r[-2]) if r[-2] else None, "extra": json.loads(r[-1]) if r[-1] else {}}
            for r in rows
        ]

    def invalid_kinds(self, generation: int) -> dict[int, list[Invalid]]:
        """slot -> the ``Invalid`` kinds of its invalid attempts in ``generation``, in order (what resume counts again)."""
        rows = self._db.execute("SELECT slot, invalid FROM trials WHERE generation = ? AND valid = 0 ORDER BY id", (generation,)).fetchall()
        out: dict[int, list[Invalid]] = {}
        for slot, kind in rows:
            out.setdefault(slot, []).append(Invalid(kind) if kind else Invalid.ERROR)
        return out

    def slot_rigs(self, generation: int) -> dict[int, str]:
        """slot -> the rig that walked its valid trial in ``generation`` (a fleet session's; none on one rig)."""
        rows = self._db.execute("SELECT slot, rig FROM trials WHERE generation = ? AND valid = 1 AND rig IS NOT NULL", (generation,)).fetchall()
        return dict(rows)

    def failed_slots(self, generation: int) -> set[int]:
        """The slots of ``generation`` recorded as failed (their genome kept failing)."""
        return {r[0] for r in self._db.execute("SELECT slot FROM trials WHERE generation = ? AND failed = 1", (generation,)).fetchall()}

    def valid_per_slot(self) -> dict[tuple[int, int], int]:
        """(generation, slot) -> how many valid trials it holds (the journal keeps at most one)."""
        rows = self._db.execute("SELECT generation, slot, count(*) FROM trials WHERE valid = 1 GROUP BY generation, slot").fetchall()
        return {(g, s): n for g, s, n in rows}

    def trial_results(self, with_failed: bool = False) -> list[Any]:
        """Every attempt in order: (generation, slot, genome, result or None) [+ failed, with ``with_failed``]."""
        rows = self._db.execute(
            "SELECT generation, slot, genome, valid, failed, fitness, distance, speed, joint_travel, clamped, period_distance FROM trials ORDER BY id"
        ).fetchall()
        if with_failed:
            return [(g, s, json.loads(genome), _result(r) if valid else None, bool(failed)) for g, s, genome, valid, failed, *r in rows]
        return [(g, s, json.loads(genome), _result(r) if valid else None) for g, s, genome, valid, _, *r in rows]

    def valid_trials(self, generation: int) -> dict[int, tuple[np.ndarray, TrialResult]]:
        """slot -> (genome, result) of the valid trials journaled for ``generation``."""
        rows = self._db.execute(
            "SELECT slot, genome, fitness, distance, speed, joint_travel, clamped, period_distance FROM trials WHERE generation = ? AND valid = 1",
            (generation,),
        ).fetchall()
        return {r[0]: (np.array(json.loads(r[1]), dtype=float), _result(r[2:])) for r in rows}

    def finish_generation(self, generation: int, fitness: np.ndarray, state_after: dict[str, Any]) -> dict[str, float]:
        """Store generation statistics and the optimizer state after its tell, atomically."""
        stats = generation_stats(fitness)
        with self._db:
            self._db.execute(
                "INSERT INTO generations (generation, n, best, mean, std, min, median, best_slot, wall_time) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (generation, stats["n"], stats["best"], stats["mean"], stats["std"], stats["min"], stats["median"], stats["best_slot"], time.time()),
            )
            self._db.execute("INSERT INTO states (generation, json) VALUES (?, ?)", (generation + 1, json.dumps(state_after)))
        return stats

    def save_batch(self, generation: int, genomes: np.ndarray) -> None:
        """Journal the genomes asked for ``generation`` (committed before any of its trials walks)."""
        with self._db:
            self._db.execute("INSERT INTO batches (generation, genomes) VALUES (?, ?)", (generation, _genome_json(genomes)))

    def batch(self, generation: int) -> np.ndarray | None:
        """The journaled batch of ``generation`` (None: not asked yet, or a journal from before batches)."""
        row = self._db.execute("SELECT genomes FROM batches WHERE generation = ?", (generation,)).fetchone()
        return None if row is None else np.array(json.loads(row[0]), dtype=float)

    def save_state(self, generation: int, state: dict[str, Any]) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO states (generation, json) VALUES (?, ?)", (generation, json.dumps(state)))

    def last_state(self) -> tuple[int, dict[str, Any]] | None:
        row = self._db.execute("SELECT generation, json FROM states ORDER BY generation DESC LIMIT 1").fetchone()
        return None if row is None else (row[0], json.loads(row[1]))

    def generations(self) -> list[dict[str, float]]:
        cols = ("generation", "n", "best", "mean", "std", "min", "median", "best_slot")
        return [dict(zip(cols, r)) for r in self._db.execute(f"SELECT {', '.join(cols)} FROM generations ORDER BY generation")]

    def generation_fitness(self, generation: int) -> np.ndarray:
        rows = self._db.execute("SELECT fitness FROM trials WHERE generation = ? AND valid = 1 ORDER BY slot", (generation,)).fetchall()
        return np.array([r[0] for r in rows], dtype=float)

    def best(self) -> dict[str, Any] | None:
        row = self._db.execute(
            "SELECT id, generation, slot, genome, fitness, distance, speed, joint_travel, clamped, period_distance FROM trials"
            " WHERE valid = 1 AND failed = 0 ORDER BY fitness DESC, id ASC LIMIT 1"
        ).fetchone()
        if row is None:
            return None
        return {"trial": row[0], "generation": row[1], "slot": row[2], "genome": json.loads(row[3]), **_result(row[4:]).to_dict()}

    def count_trials(self) -> tuple[int, int]:
        """(valid, invalid) attempts journaled."""
        valid, total = self._db.execute("SELECT coalesce(sum(valid), 0), count(*) FROM trials").fetchone()
        return int(valid), int(total - valid)

    def export(self, gene_names: tuple[str, ...] | None = None) -> dict[str, Path]:
        """Write evaluations.csv, generations.csv, best.json and settings.json next to the journal."""
        out = {k: self.folder / k for k in ("evaluations.csv", "generations.csv", "best.json", "settings.json")}
        rows = self._db.execute(
            "SELECT id, generation, slot, valid, reason, fitness, distance, speed, joint_travel, clamped, period_distance, genome, wall_time"
            " FROM trials ORDER BY id"
        ).fetchall()
        with open(out["evaluations.csv"], "w", newline="") as fh:
            w = csv.writer(fh)
            dim = len(json.loads(rows[0][11])) if rows else 0
            names = list(gene_names) if gene_names and len(gene_names) == dim else [f"g{i}" for i in range(dim)]
            w.writerow(["trial", "generation", "slot", "valid", "reason", *RESULT_FIELDS, *names, "wall_time"])
            for r in rows:
                w.writerow([*r[:11], *json.loads(r[11]), r[12]])
        with open(out["generations.csv"], "w", newline="") as fh:
            w = csv.writer(fh)
            gens = self.generations()
            w.writerow(["generation", "n", "best", "mean", "std", "min", "median", "best_slot"])
            w.writerows([g[k] for k in ("generation", "n", "best", "mean", "std", "min", "median", "best_slot")] for g in gens)
        best = self.best()
        if best is not None and gene_names and len(gene_names) == len(best["genome"]):
            best["genes"] = dict(zip(gene_names, best["genome"]))
        out["best.json"].write_text(json.dumps(best, indent=2) + "\n")
        out["settings.json"].write_text(json.dumps(self.settings.to_dict(), indent=2, sort_keys=True) + "\n")
        return out


def _schema_version(db: sqlite3.Connection) -> int:
    """0 = a new, empty file; 1 = the first schema (no user_version, but a settings table); else user_version."""
    version = int(db.execute("PRAGMA user_version").fetchone()[0])
    if version == 0 and db.execute("SELECT count(*) FROM sqlite_master WHERE name = 'settings'").fetchone()[0]:
        return 1
    return version


_COLUMNS = (
    ("trials", "invalid", "TEXT"), ("checks", "invalid", "TEXT"), ("trials", "failed", "INTEGER NOT NULL DEFAULT 0"),  # schema 2
    ("trials", "rig", "TEXT"), ("trials", "calibration", "TEXT"), ("checks", "rig", "TEXT"), ("checks", "calibration", "TEXT"),  # schema 4
)


def _add_missing_columns(db: sqlite3.Connection) -> None:
    """The columns schemas 2 and 4 added to older tables, where a journal lacks them."""
    for table, column, kind in _COLUMNS:
        if column not in {r[1] for r in db.execute(f"PRAGMA table_info({table})")}:
            db.execute(f"ALTER TABLE {table} ADD COLUMN {column} {kind}")


def _upgrade_from_1(db: sqlite3.Connection) -> None:
    """Schema 1 -> 4 in one transaction: the ``invalid`` kind column, and the rig-only settings moved into the settings
    (``batches``, new in 3, starts empty; ``rig`` and ``calibration``, new in 4, are NULL: one rig)."""
    db.executescript(_SCHEMA)  # tables an early journal lacks (created with the new columns)
    db.execute("BEGIN IMMEDIATE")  # explicit: sqlite3 would run the ALTERs outside a transaction
    try:
        _add_missing_columns(db)
        for table in ("trials", "checks"):  # the kind of each invalid trial, from its text
            for row_id, reason in db.execute(f"SELECT id, reason FROM {table} WHERE valid = 0").fetchall():
                db.execute(f"UPDATE {table} SET invalid = ? WHERE id = ?", (Invalid.from_label(reason).value, row_id))
        row = db.execute("SELECT json FROM settings").fetchone()
        config_row = db.execute("SELECT json FROM meta WHERE key = 'config'").fetchone()
        if row is not None and config_row is not None:
            settings, config = json.loads(row[0]), json.loads(config_row[0])
            names = setting_names()
            settings.update({k: v for k, v in config.get("session", {}).items() if k in names and k not in settings})
            rig = {k: v for k, v in config.get("rig", {}).items() if k not in ("robot", "morphology")}
            db.execute("UPDATE settings SET json = ?", (json.dumps(settings, sort_keys=True),))
            db.execute("UPDATE meta SET json = ? WHERE key = 'config'", (json.dumps({"rig": rig, "safety": config.get("safety", {})}, sort_keys=True),))
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    except BaseException:
        db.rollback()
        raise
    db.commit()


def _attributed(outcome: Outcome) -> tuple[Outcome, str | None, str | None]:
    """The outcome without its rig attribution (``extra``'s ``rig`` and ``rig_calibration``), the rig and its digest."""
    extra = outcome.extra or {}
    if RIG not in extra:
        return outcome, None, None
    rest = {k: v for k, v in extra.items() if k not in (RIG, RIG_CALIBRATION)}
    return replace(outcome, extra=rest or None), str(extra[RIG]), extra.get(RIG_CALIBRATION)


def _genome_json(genome: np.ndarray) -> str:
    return json.dumps(np.asarray(genome, dtype=float).tolist())


def _kind(outcome: Outcome) -> str | None:
    return None if outcome.invalid is None else outcome.invalid.value


def _json_or_none(d: dict[str, Any] | None) -> str | None:
    return None if d is None else json.dumps(d, allow_nan=True)


def _result(values: tuple) -> TrialResult:
    fitness, distance, speed, travel, clamped, period = values
    return TrialResult(fitness=fitness, distance=distance, speed=speed, joint_travel=travel, clamped=int(clamped), period_distance=tuple(json.loads(period)))
