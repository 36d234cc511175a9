"""The docs run as written: every command block marked ``<!-- doc-test -->`` in README.md and docs/ is run here.

A marked block is the indented code block after the marker (in a list item,
indented deeper). Each ``hilgait ...``
line runs through the real CLI in a scratch folder holding a copy of
``examples/``; what a reader types as a placeholder (``logs/<session>``) is
filled in, and a session line gets the small budget and ``--no-live`` a test
can afford (``SMALL``), as a reader may add flags, and ``twin fit`` runs in
this process (``--workers 1``); nothing else is changed.
``hilgait virtual-bus`` starts in the background (a terminal of its own in the
docs) and is stopped at the end. The config block of docs/config.md must parse
as a config, key for key.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from hilgait.calibration.file import load_calibration
from hilgait.cli import main
from hilgait.trials.session.config import parse_config
from hilgait.trials.session.journal import Journal

ROOT = Path(__file__).resolve().parents[1]
MARK = "<!-- doc-test -->"
SESSION = "logs/session"  # what the docs' logs/<session> becomes
# Flags a session line gets here: the docs' own budgets walk for minutes.
SMALL = ["--no-live", "--pop", "4", "--gens", "1", "--periods", "1", "--warmup-periods", "0", "--rewalk", "1"]


def marked_blocks(path: Path) -> list[list[str]]:
    """The ``hilgait`` command lines of each marked block in ``path`` (comments stripped), in order."""
    lines = path.read_text().splitlines()
    blocks = []
    for i, line in enumerate(lines):
        if line.strip() != MARK:
            continue
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        block = []
        while j < len(lines) and (lines[j].startswith("    ") or not lines[j].strip()):
            text = lines[j].split(" # ")[0].strip()
            if text.startswith("hilgait "):
                block.append(text)
            j += 1
        assert block, f"{path.name}:{i + 1}: {MARK} marks no block of hilgait commands"
        blocks.append(block)
    return blocks


def argv_of(line: str) -> list[str]:
    argv = line.replace("logs/<session>", SESSION).split()[1:]
    if argv[:2] == ["twin", "record"]:  # its design is its budget: the docs' is small already
        return [*argv, "--no-live", "--out", SESSION]
    if argv[:2] == ["twin", "fit"]:  # in this process: a pool's start-up costs more than its 8 evaluations (tests/test_twin_fit.py runs one)
        return [*argv, "--workers", "1"]
    starts = (argv[0] == "evolve" and "--resume" not in argv) or argv[0] == "dry-run"
    return [*argv, *SMALL, "--out", SESSION] if starts else argv


@pytest.fixture
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run_lines(lines: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    for line in lines:
        rc = main(argv_of(line))
        out = capsys.readouterr()
        assert rc == 0, f"`{line}` (as {' '.join(argv_of(line))}) exited {rc}:\n{out.err}"
        assert "Traceback" not in out.err


@pytest.mark.slow  # not wall time (the dry run is on simulated time), but ~9 s of CPU
def test_the_readmes_dry_run_runs_as_written(scratch: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (block,) = marked_blocks(ROOT / "README.md")
    run_lines(block, capsys)
    assert (scratch / SESSION / "journal.sqlite").is_file()


@pytest.mark.realtime
def test_the_operators_rehearsal_runs_as_written(scratch: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """docs/operator.md section 0: the stand-in robot in one terminal (here a process), the evening in the other, on
    examples/virtual-rig.toml (the config a user copies for the robot): the links on ptys, its calibration, the real
    session path, the journal's robot and calibration, the stand-in gone without its links when stopped.

    Real time on ptys is what it rehearses. The doctor's verdict tolerates a busy host (the config's reply margin); a
    session a busy host refused before it walked ("the bus is too slow"), or whose trials it made late ten times, is
    waited for and resumed, as its one-line error says. The stand-in gets a minute to start.
    """
    serve, evening = marked_blocks(ROOT / "docs" / "operator.md")
    assert len(serve) == 1 and serve[0].startswith("hilgait virtual-bus ")
    rig = subprocess.Popen(
        [sys.executable, "-m", "hilgait", *serve[0].split()[1:]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not (scratch / "virtual-rig" / "calibration.toml").is_file():
            assert rig.poll() is None, f"virtual-bus ended: {rig.stderr.read() if rig.stderr else ''}"
            assert time.monotonic() < deadline, "virtual-bus made no links within 60 s"
            time.sleep(0.2)
        assert all(os.path.realpath(scratch / "virtual-rig" / link).startswith("/dev/pts/") for link in ("servos", "encoder"))
        assert load_calibration(scratch / "virtual-rig" / "calibration.toml").hub.counts_per_lap == 2400.0
        for line in evening:
            argv = argv_of(line)
            for k in range(4):
                rc = main(argv)
                out = capsys.readouterr()
                if rc == 0 or argv[0] != "evolve" or k == 3:
                    break
                busy = "too slow" in out.err or "a host that could not keep the tick" in out.err  # refused at its start, or late 10 times
                assert busy and f"continue with  hilgait evolve --resume {SESSION}" in out.err, out.err  # a busy host: wait, resume as told
                argv = ["evolve", "--resume", SESSION, "--no-live"]
                time.sleep(15.0)
            assert rc == 0, f"`{line}` (as {' '.join(argv)}) exited {rc}:\n{out.err}"
            assert "Traceback" not in out.err
        with Journal.open(scratch / SESSION) as journal:
            assert journal.settings.robot == "dynamixel" and "counts_per_lap" in journal.meta("calibration")
    finally:
        os.killpg(rig.pid, signal.SIGTERM)
        rig.wait(30)
    assert rig.returncode == 0
    assert not (scratch / "virtual-rig" / "servos").exists()  # the stand-in removes its links when stopped
    assert (scratch / SESSION / "report.png").is_file()  # the evening's last line: the report


@pytest.mark.slow  # simulated time, but ~20 s of CPU (9 trials walked, then a fit)
def test_the_twin_fit_rehearsal_runs_as_written_and_ends_with_a_twin(scratch: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (block,) = marked_blocks(ROOT / "docs" / "twin.md")
    assert [line.split()[1:3] for line in block] == [["twin", "record"], ["twin", "fit"]]
    run_lines(block, capsys)
    assert "[fit]" in (scratch / "twin.toml").read_text()  # a rehearsal ends with a fitted twin, however rough


def test_the_config_reference_parses_key_for_key() -> None:
    """docs/config.md's example is a config hilgait accepts: every key it documents exists, every value is valid."""
    text = (ROOT / "docs" / "config.md").read_text()
    block = re.search(r"```toml\n(.*?)```", text, re.S)
    assert block is not None
    cfg = parse_config(tomllib.loads(block.group(1)), "docs/config.md")
    assert cfg.session.optimizer == "ga" and cfg.session.rewalk_top == 3
