"""Setting up an on-robot session: everything is checked before anything is written, and resume needs nothing but the folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from journal_probe import cut_after

from hilgait.calibration.file import Calibration, HubCal, save_calibration
from hilgait.cli import main
from hilgait.sim_twin.pty_rig import AttachmentSpec, start_rig
from hilgait.trials.app.hardware import ENCODER_COUNTS_PER_LAP
from hilgait.trials.session.journal import Journal


@pytest.mark.parametrize(
    "rig, words",
    [
        ('port = "/dev/ttyUSB97"\nencoder_port = "/dev/ttyACM0"', ["[rig].port", "/dev/ttyUSB97 does not exist", "serial ports here", "--resume DIR --port P"]),
        ('port = "/dev/null"', ["no hub sensor", "encoder_port"]),
        ('port = "/dev/null"\nencoder_port = "/dev/null"\ncalibration = "missing-cal.toml"', ["[rig].calibration", "missing-cal.toml", "hilgait calibrate"]),
        ('port = "/dev/null"\nencoder_port = "/dev/ttyACM97"', ["[rig].encoder_port", "/dev/ttyACM97 does not exist"]),
    ],
)
def test_a_rig_that_cannot_open_is_refused_before_a_folder_exists(tmp_path: Path, capsys: pytest.CaptureFixture[str], rig: str, words: list[str]) -> None:
    config = tmp_path / "rig.toml"
    config.write_text(f'[rig]\nrobot = "dynamixel"\nmorphology = "static"\n{rig}\n')
    out = tmp_path / "session"
    assert main(["evolve", "--config", str(config), "--no-live", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not out.exists()


def test_robot_without_a_config_needs_a_port_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "session"
    assert main(["evolve", "--robot", "dynamixel", "--out", str(out)]) == 2
    assert "--port PORT" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.realtime
def test_resume_from_elsewhere_uses_the_journaled_calibration(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """The calibration file is gone and the user is in another directory: the session's own copy is used."""
    encoder = AttachmentSpec("hilgait.sim_twin.virtual_encoder:VirtualEncoder", {"counts_per_lap": ENCODER_COUNTS_PER_LAP})
    with start_rig("nofoot", attachments=[encoder]) as rig:
        work = tmp_path / "work"
        work.mkdir()
        monkeypatch.chdir(work)
        save_calibration(Calibration(hub=HubCal(counts_per_lap=ENCODER_COUNTS_PER_LAP)), work / "calibration.toml")
        (work / "rig.toml").write_text(
            f'[rig]\nrobot = "dynamixel"\nmorphology = "nofoot"\nport = "{rig.port}"\nencoder_port = "{rig.attachments[0]["port"]}"\n'
            'calibration = "calibration.toml"\nreply_margin_ms = 20.0\n'
            '[session]\noptimizer = "random"\npop = 2\ngens = 1\nperiods = 1\nwarmup_periods = 0\nmove_s = 0.3\nreference_every = 0\nreevaluate_elite = false\n'
            'rewalk = 0\n'  # a rig's default re-walks the top gaits 3 times each: 6 more walks in real time that nothing here checks
        )
        out = tmp_path / "session"
        assert main(["evolve", "--config", "rig.toml", "--no-live", "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        assert "generation 1 trial" in printed and " m/s, fitness " in printed  # --no-live: one plain line per trial
        os.remove(work / "calibration.toml")
        elsewhere = tmp_path / "elsewhere"
        elsewhere.mkdir()
        monkeypatch.chdir(elsewhere)
        cut_after(out, 1)  # a crash after the first trial
        assert main(["evolve", "--resume", str(out), "--no-live"]) == 0  # opens the rig again with the journal's copy
    with Journal.open(out) as journal:
        assert journal.count_trials()[0] == 2
        assert "counts_per_lap" in journal.meta("calibration")
