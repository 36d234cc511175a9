"""Start or resume an on-robot session folder: config checks first, then the journal, then the rig.

Order matters for "nothing is lost": a broken config (or a missing port,
calibration or sensor) is refused before any folder exists; the journal keeps
the config and the calibration it ran with, so ``--resume`` needs nothing else.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from hilgait.optimizer import Optimizer
from hilgait.trials.config import Config, parse_config
from hilgait.trials.journal import Journal
from hilgait.trials.rig_session import run_rig_session, seeds_from, settings_for
from hilgait.trials.rigs import Rig
from hilgait.trials.session import export_session

RigOpener = Callable[[Config], contextlib.AbstractContextManager[Rig]]


def config_to_dict(cfg: Config) -> dict[str, Any]:
    d = asdict(cfg)
    d["safety"] = {k: list(v) if isinstance(v, tuple) else v for k, v in d["safety"].items()}
    return d


def start_session(folder: Path, cfg: Config, calibration_text: str = "", **meta: Any) -> Journal:
    """A new session folder holding the settings, the full config and the calibration used (one atomic write)."""
    seeds = seeds_from(cfg.session.seed_from, cfg.rig.morphology, cfg.session.pop)
    settings = settings_for(cfg, seeds)  # validates before anything is written
    return Journal.create(folder, settings.to_dict(), {"config": config_to_dict(cfg), "calibration": calibration_text, **meta})


def resume_session(folder: Path) -> tuple[Journal, Config]:
    journal = Journal.open(folder)
    stored = journal.meta("config")
    if stored is None:
        journal.close()
        raise ValueError(f"{folder} is a twin session (no rig config stored): resume it with plain `hilgait evolve --resume {folder}`")
    return journal, parse_config(stored, f"{folder} (stored config)")


def run_folder(journal: Journal, cfg: Config, open_rig: RigOpener, live: bool = True) -> tuple[Optimizer, dict[str, Path]]:
    """Drive the session in ``journal`` on the rig ``open_rig`` builds; export on every way out."""
    try:
        with open_rig(cfg) as rig:
            opt = run_rig_session(journal, rig, cfg, live=live)
    except BaseException:
        _export_quietly(journal)  # the CSVs and best.json as far as the session got; the error goes on
        raise
    return opt, export_session(journal)


def _export_quietly(journal: Journal) -> None:
    if journal.count_trials() == (0, 0):
        return
    try:
        export_session(journal)
    except Exception as exc:  # never hide why the session stopped behind an export problem
        print(f"(could not export the session files: {exc})")
