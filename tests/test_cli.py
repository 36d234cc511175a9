"""Each subcommand's main path on the twin, end to end through ``hilgait.cli.main``: exit code,
printed lines, files written, journal contents.

The rig-side commands (doctor, scan, virtual-bus, calibrate joints, the dry run's live view)
are in test_cli_rig.py, ``--seed-from`` in test_warm_start.py, bad input in test_user_errors.py.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from hilgait.cli import main
from hilgait.trials.session.journal import Journal

TINY = ["--periods", "1", "--warmup", "0"]


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished twin session: GA, pop 4 x 2 generations, one scored period a trial."""
    folder = tmp_path_factory.mktemp("cli") / "s"
    assert main(["evolve", "--robot", "twin", "--pop", "4", "--gens", "2", "--seed", "2", *TINY, "--workers", "1", "--out", str(folder)]) == 0
    return folder


def test_report_draws_report_png_and_prints_the_summary(session: Path, capsys) -> None:
    (session / "report.png").unlink(missing_ok=True)
    assert main(["report", str(session)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{session}: 2/2 generations") and "8 valid and 0 invalid trials" in lines[0]
    with Journal.open(session) as journal:
        best = journal.best()
    assert best is not None
    at = next(i for i, line in enumerate(lines) if line.startswith("session's best (best single trial)") and f"fitness {best['fitness']:.2f};" in line)
    assert f"1 walk: {best['speed']:.3f} m/s" in lines[at]  # its evidence: a GA session walks a genome once
    assert "touch_down_x" in lines[at + 1] and "ankle_extension_offset" in lines[at + 1]  # the best gait in Table 1's units
    assert lines[at + 2].strip().startswith("walk it: hilgait play --morphology active --genome ")
    assert lines[-1] == f"report: {session / 'report.png'}"
    assert (session / "report.png").read_bytes()[:4] == b"\x89PNG"
    with open(session / "evaluations.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 8
    assert json.loads((session / "best.json").read_text())["fitness"] == best["fitness"]


def test_play_walks_the_default_gait_and_a_given_genome_on_the_twin(session: Path, capsys) -> None:
    assert main(["play", "--morphology", "active", *TINY]) == 0
    out = capsys.readouterr().out
    assert out.startswith("active") and "distance" in out and "speed" in out and "fitness" in out
    best = json.loads((session / "best.json").read_text())
    genome = ",".join(repr(float(g)) for g in best["genome"])
    assert main(["play", "--morphology", "active", "--genome", genome, *TINY]) == 0
    assert f"fitness {best['fitness']:8.2f}" in capsys.readouterr().out  # the session's best, walked again: the same score


@pytest.mark.slow  # a study and its resume: ~4 s of CPU
def test_study_writes_table_3_and_fig_5_and_a_second_run_resumes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "study"
    argv = ["study", "--pop", "4", "--gens", "1", "--seeds", "1", "--morphologies", "nofoot", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "| fitness |" in printed and "paper fitness (Box2D)" in printed
    for name in ("study.md", "study.csv", "study.png"):
        assert (out / name).is_file(), name
    runs = sorted(p.name for p in (out / "nofoot").iterdir())
    assert runs == ["p0.3-s1", "p0.5-s1", "p0.7-s1"]
    with open(out / "study.csv") as fh:
        rows = {(r["morphology"], r["quantity"]) for r in csv.DictReader(fh)}
    assert ("nofoot", "fitness") in rows and ("nofoot", "best_of_run_mean") in rows
    with Journal.open(out / "nofoot" / "p0.5-s1") as journal:
        assert journal.settings.mutation == 0.5 and journal.count_trials() == (4, 0)

    assert main(argv) == 0  # finished runs are resumed: nothing walked again
    capsys.readouterr()
    with Journal.open(out / "nofoot" / "p0.5-s1") as journal:
        assert journal.count_trials() == (4, 0)
    assert main([*argv[:2], "8", *argv[3:]]) == 2  # other settings into the same folder: refused
    assert "was run with other settings" in capsys.readouterr().err


def test_demo_prints_its_progress_and_a_replay_command_for_the_best_gait(tmp_path: Path, monkeypatch, capsys) -> None:
    """The demo's path and printout on a smaller budget than its own (pop 24 x 8: a minute or two): the front door's
    summary, whose walk-it command walks the session's best again."""
    import hilgait.trials.app.demo as app

    monkeypatch.setattr(app, "DEMO", replace(app.DEMO, pop=4, gens=2, periods=2, warmup_periods=0))
    out = tmp_path / "demo"
    assert main(["demo", "--workers", "1", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("hilgait demo: the paper's GA on the PyBullet twin, active morphology, pop 4 x 2 generations")
    assert any(line.startswith("stopped: ") and "8 valid and 0 invalid trials" in line for line in lines)
    assert f"session folder: {out}" in lines and f"plot: {out / 'fitness.png'}" in lines
    assert (out / "fitness.png").is_file() and (out / "best.json").is_file() and (out / "journal.sqlite").is_file()
    replay = next(line.strip() for line in lines if line.strip().startswith("walk it: hilgait play "))
    best = json.loads((out / "best.json").read_text())
    assert main(replay.split("hilgait ", 1)[1].split() + ["--periods", "2", "--warmup", "0"]) == 0
    walked = float(capsys.readouterr().out.split("fitness")[1].split()[0])
    assert walked == pytest.approx(best["fitness"], rel=0.05)  # the printed genome (4 decimals) walks the best gait again


@pytest.mark.slow  # measures: several seconds of evaluations per morphology
def test_bench_twin_prints_a_row_per_morphology(capsys) -> None:
    assert main(["bench", "twin", "--repeats", "1"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert [r.split()[0] for r in rows] == ["nofoot", "static", "active"]
    assert all(float(r.split()[1]) > 0 for r in rows)  # evaluations per second


@pytest.mark.realtime
def test_evolve_on_ray_gives_the_serial_session(tmp_path: Path) -> None:
    """``--ray`` (a local Ray of 2 CPUs, started and shut down by the command) walks the same trials as serial."""
    flags = ["evolve", "--robot", "twin", "--pop", "4", "--gens", "1", "--seed", "4", *TINY]
    on_ray = [sys.executable, "-m", "hilgait", *flags, "--ray", "--workers", "2", "--out", str(tmp_path / "ray")]
    proc = subprocess.run(on_ray, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"session folder: {tmp_path / 'ray'}" in proc.stdout
    assert main([*flags, "--workers", "1", "--out", str(tmp_path / "serial")]) == 0
    with Journal.open(tmp_path / "ray") as ray, Journal.open(tmp_path / "serial") as serial:
        assert sorted(ray.trial_results(), key=lambda t: t[:2]) == sorted(serial.trial_results(), key=lambda t: t[:2])
        assert ray.last_state() == serial.last_state()
