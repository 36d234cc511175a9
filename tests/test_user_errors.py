"""Every bad input a user can give meets one clear line (``hilgait CMD: error: ...``, exit 2), never a traceback.

``cli.main`` catches ``UserError`` only; these pin the message of each bad-input
path through the CLI, so a path re-typed to ``ValueError`` (a traceback) fails here.
One table: (argv, files to write first, words the error line must hold).
``{d}`` in argv or a file is the test's folder; every case runs in it.
"""

from __future__ import annotations

import json
import sqlite3

import pytest

from hilgait.cli import main
from hilgait.morphology import NOFOOT
from hilgait.robot.jointmap import default_joint_map
from hilgait.trials.session.journal import JOURNAL, SCHEMA_VERSION

PORT = "{d}/ttyUSB9"  # a servo bus port that does not exist (the error comes first, or names it)
NOFOOT_MAP = json.dumps(default_joint_map(NOFOOT).to_dict())
DUPLICATE_ID_MAP = NOFOOT_MAP.replace('"id": 2', '"id": 1')
CAMERA_CAL = """version = 1
[camera]
width = 640
height = 480
matrix = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
distortion = [0.0, 0.0, 0.0, 0.0, 0.0]
rms_px = 0.3
[marker]
centre = [0.0, 0.0, 1.0]
normal = [0.0, 0.0, 1.0]
zero = [1.0, 0.0, 0.0]
radius = 0.5
"""
GARBAGE_CAL = "version = 1\n[hub\npath_radius = 0.5\n"

# (id, argv, {file: content}, words the error line holds)
CASES = [
    # --genome
    ("genome-not-numbers", ["play", "--genome", "abc"], {}, ["genome 'abc' is not a comma-separated list of numbers", "best.json"]),
    ("genome-wrong-length", ["play", "--genome", "0.5,0.5"], {}, ["genome for morphology 'active' must be 9 numbers in [0, 1]", "got 2 numbers"]),
    ("genome-outside-the-cube", ["play", "--morphology", "nofoot", "--genome", "1.5,0.5,0.5,0.5,-0.1,0.5"], {},
     ["genes must be in [0, 1]", "touch_down_x = 1.5", "lift_off_control_x = -0.1"]),
    ("genome-nan", ["play", "--morphology", "nofoot", "--genome", "0.5,0.5,0.5,0.5,0.5,nan"], {},
     ["non-finite values (NaN/inf) in: lift_off_control_y"]),
    ("rig-baud", ["evolve", "--config", "rig.toml", "--port", "/dev/null", "--out", "s"], {"rig.toml": "[rig]\nbaud = 12345\n"},
     ["[rig].baud: 12345 is not an AX-18 rate", "1000000"]),
    # morphologies
    ("morphology-in-config", ["evolve", "--config", "rig.toml", "--out", "s"], {"rig.toml": '[rig]\nmorphology = "biped"\n'},
     ["rig.toml: [rig].morphology: 'biped' is not one of nofoot, static, active"]),
    ("morphology-flag", ["calibrate", "joints", "--port", PORT, "--morphology", "biped"], {},
     ["unknown morphology 'biped': choose one of nofoot, static, active"]),
    # config TOML
    ("config-typo", ["evolve", "--config", "rig.toml", "--out", "s"], {"rig.toml": "[session]\npopp = 4\n"},
     ["rig.toml: [session]: unknown key 'popp' (did you mean 'pop'?)", "known keys:"]),
    ("config-missing", ["evolve", "--config", "none.toml", "--out", "s"], {}, ["none.toml: config file not found", "docs/config.md"]),
    ("config-duty", ["evolve", "--config", "rig.toml", "--out", "s"], {"rig.toml": "[session]\nduty = 0.3\n"},
     ["rig.toml: [session].duty must be in [0.5, 1) so one foot is always down, got 0.3"]),
    ("config-ga-pop", ["evolve", "--config", "rig.toml", "--out", "s"], {"rig.toml": "[session]\npop = 2\n"},
     ["[session]", "GA population must be >= 4", "got 2"]),
    # --faults
    ("faults-unknown", ["dry-run", "--faults", "bogus=1", "--out", "s", "--no-live"], {}, ["--faults: cannot read 'bogus=1'", "use drop=F"]),
    ("faults-range", ["dry-run", "--faults", "drop=2", "--out", "s", "--no-live"], {}, ["--faults drop=2.0: a fraction in [0, 1]"]),
    ("faults-pair", ["virtual-bus", "--faults", "heat=a:b"], {}, ["--faults: cannot read 'heat=a:b'", "heat=SERVO:C"]),
    # calibration file
    ("calibration-missing-track", ["track", "--calibration", "none.toml", "--video", "x.avi"], {},
     ["calibration file none.toml does not exist", "hilgait calibrate"]),
    ("calibration-garbage-track", ["track", "--calibration", "cal.toml", "--video", "x.avi"], {"cal.toml": GARBAGE_CAL},
     ["calibration file cal.toml is not valid TOML"]),
    ("calibration-garbage-calibrate", ["calibrate", "hub", "--out", "cal.toml", "--radius", "0.5"], {"cal.toml": GARBAGE_CAL},
     ["calibration file cal.toml is not valid TOML"]),
    ("calibration-is-a-folder", ["calibrate", "hub", "--out", "{d}", "--radius", "0.5"], {}, ["calibration file", "cannot read it"]),
    ("calibration-unwritable", ["calibrate", "hub", "--out", "no/such/dir/cal.toml", "--radius", "0.5"], {},
     ["cannot write the calibration file no/such/dir/cal.toml"]),
    ("calibration-no-camera", ["track", "--calibration", "cal.toml", "--video", "x.avi"], {"cal.toml": "version = 1\n"},
     ["the calibration has no [camera] section", "hilgait calibrate camera"]),
    ("calibration-no-counts", ["track", "--calibration", "cal.toml", "--encoder", PORT], {"cal.toml": "version = 1\n"},
     ["the calibration has no [hub].counts_per_lap"]),
    # joint map JSON
    ("jointmap-duplicate-id-play", ["play", "--robot", "dynamixel", "--port", PORT, "--morphology", "nofoot", "--joint-map", "map.json"],
     {"map.json": DUPLICATE_ID_MAP}, ["joint map: servo IDs must be unique, got [1, 1, 4, 5]"]),
    ("jointmap-duplicate-id-doctor", ["doctor", "--port", PORT, "--morphology", "nofoot", "--joint-map", "map.json"],
     {"map.json": DUPLICATE_ID_MAP}, ["servo IDs must be unique"]),
    ("jointmap-not-json", ["doctor", "--port", PORT, "--joint-map", "map.json"], {"map.json": "not json"}, ["joint map map.json: not valid JSON"]),
    ("jointmap-missing", ["doctor", "--port", PORT, "--joint-map", "none.json"], {}, ["joint map none.json: cannot read it", "--joint-map"]),
    ("jointmap-other-morphology", ["doctor", "--port", PORT, "--morphology", "active", "--joint-map", "map.json"],
     {"map.json": NOFOOT_MAP}, ["joint map for 'nofoot' names", "morphology 'active' needs"]),
    # journals and session folders
    ("report-no-journal", ["report", "{d}"], {}, ["is not a session folder: it holds no", JOURNAL]),
    ("resume-no-folder", ["evolve", "--resume", "nowhere"], {}, ["nowhere is not a session folder: it does not exist"]),
    ("seed-from-no-folder", ["evolve", "--seed-from", "nowhere", "--out", "s"], {}, ["nowhere is not a session folder: it does not exist"]),
    ("journal-not-sqlite", ["report", "old"], {"old/journal.sqlite": "garbage"}, ["old/journal.sqlite is not a usable SQLite journal"]),
    # session settings as flags
    ("pop-0", ["evolve", "--pop", "0", "--out", "s"], {}, ["pop: must be > 0, got 0"]),
    ("ga-pop-2", ["evolve", "--pop", "2", "--out", "s"], {}, ["GA population must be >= 4 (one per quarter), got 2", "--pop"]),
    ("cmaes-pop-1", ["evolve", "--optimizer", "cmaes", "--pop", "1", "--out", "s"], {}, ["CMA-ES population must be >= 2, got 1"]),
    ("mutation", ["evolve", "--mutation", "1.5", "--out", "s"], {}, ["mutation: a probability in (0, 1], got 1.5"]),
    ("periods-play", ["play", "--periods", "0"], {}, ["periods must be >= 1"]),
    ("workers-0-evolve", ["evolve", "--workers", "0", "--out", "s"], {}, ["--workers must be >= 1, got 0"]),
    ("workers-0-study", ["study", "--workers", "0", "--out", "s"], {}, ["--workers must be >= 1, got 0"]),
    ("workers-0-demo", ["demo", "--workers", "0", "--out", "s"], {}, ["--workers must be >= 1, got 0"]),
    # ports and bus flags
    ("scan-ids-range", ["scan", "--port", PORT, "--ids", "300-400"], {}, ["--ids '300-400': IDs are 0..253"]),
    ("twin-file-typo", ["play", "--twin", "twin.toml"], {"twin.toml": "version = 1\n[contactt]\nground_friction = 0.8\n"},
     ["twin.toml: unknown key 'contactt' (did you mean 'contact'?)"]),
    ("twin-file-key-typo", ["play", "--twin", "twin.toml"], {"twin.toml": "version = 1\n[contact]\nground_friciton = 0.8\n"},
     ["[contact]: unknown key 'ground_friciton' (did you mean 'ground_friction'?)"]),
    ("report-a-file", ["report", "taken"], {"taken": "mine"}, ["taken is not a session folder: it is a file"]),
    ("report-nothing", ["report", "nowhere"], {}, ["nowhere is not a session folder: it does not exist"]),
    ("scan-ids-backwards", ["scan", "--port", PORT, "--ids", "6-1"], {}, ["--ids '6-1': the first ID is after the last", "--ids 1-6"]),
    ("scan-ids-syntax", ["scan", "--port", PORT, "--ids", "a-b"], {}, ["--ids 'a-b': use FIRST-LAST"]),
    ("scan-baud", ["scan", "--port", PORT, "--baud", "12345"], {}, ["baud 12345 is not an AX-18 rate: choose one of 1000000"]),
    ("doctor-baud", ["doctor", "--port", PORT, "--baud", "12345"], {}, ["baud 12345 is not an AX-18 rate"]),
    ("play-baud", ["play", "--robot", "dynamixel", "--port", PORT, "--baud", "5"], {}, ["baud 5 is not an AX-18 rate"]),
    ("scan-no-port", ["scan", "--port", PORT], {}, ["cannot open", "ttyUSB9", "dialout"]),
    ("calibrate-joints-no-port", ["calibrate", "joints", "--port", PORT], {}, ["cannot open", "ttyUSB9"]),
    ("play-robot-needs-port", ["play", "--robot", "dynamixel"], {}, ["--robot dynamixel needs --port PORT"]),
    ("calibrate-joints-pose-syntax", ["calibrate", "joints", "--port", PORT, "--pose", "1,x"], {}, ["--pose '1,x'", "left_hip"]),
    ("calibrate-joints-pose-length", ["calibrate", "joints", "--port", PORT, "--pose", "1,2"], {}, ["--pose '1,2': need 6 finite angles"]),
    # videos, cameras and image folders
    ("video-missing-track", ["track", "--calibration", "cal.toml", "--video", "none.avi"], {"cal.toml": CAMERA_CAL},
     ["cannot open video file 'none.avi'", "check the path"]),
    ("video-missing-calibrate", ["calibrate", "hub", "--video", "none.avi", "--out", "cal.toml"], {}, ["cannot open video file 'none.avi'"]),
    ("images-missing", ["calibrate", "camera", "--images", "none"], {}, ["image directory none does not exist"]),
    ("images-none", ["calibrate", "camera", "--images", "empty"], {"empty/notes.txt": "no images here"},
     ["no images (.png, .jpg", "in empty", "hilgait synth checkerboards"]),
    ("images-unreadable", ["calibrate", "camera", "--images", "bad"], {"bad/board.png": "not a png"}, ["cannot read 1 image(s) in bad: board.png"]),
    ("images-square", ["calibrate", "camera", "--images", "empty", "--square", "0"], {}, ["--square must be > 0 m"]),
    ("track-rate", ["track", "--calibration", "cal.toml", "--video", "x.avi", "--rate", "0"], {"cal.toml": CAMERA_CAL}, ["--rate must be > 0"]),
    ("hub-laps", ["calibrate", "hub", "--encoder", PORT, "--laps", "0"], {}, ["--laps must be > 0"]),
    # synth and bench flags
    ("synth-count-0", ["synth", "checkerboards", "--count", "0", "--out", "boards"], {}, ["--count 0"]),
    ("synth-laps-0", ["synth", "video", "--laps", "0", "--out", "video"], {}, ["need --laps > 0"]),
    ("synth-out-is-a-file", ["synth", "checkerboards", "--out", "taken"], {"taken": ""}, ["--out taken: cannot make the directory"]),
    ("bench-repeats-0", ["bench", "twin", "--repeats", "0"], {}, ["--repeats must be >= 1, got 0"]),
    # --out: a file, a path under a file, a folder that cannot be made (refused before anything starts)
    ("out-is-a-file-evolve", ["evolve", "--pop", "4", "--gens", "1", "--workers", "1", "--out", "taken"], {"taken": "mine"},
     ["--out taken: that is a file, not a folder"]),
    ("out-is-a-file-dry-run", ["dry-run", "--out", "taken"], {"taken": "mine"}, ["--out taken: that is a file, not a folder"]),
    ("out-is-a-file-record", ["twin", "record", "--dry-run", "--gaits", "4", "--out", "taken"], {"taken": "mine"},
     ["--out taken: that is a file, not a folder"]),
    ("out-under-a-file", ["evolve", "--pop", "4", "--gens", "1", "--workers", "1", "--out", "taken/s"], {"taken": "mine"},
     ["--out taken/s: cannot make the session folder there (taken is a file)"]),
    ("virtual-rig-not-running", ["evolve", "--config", "rig.toml", "--out", "s"],
     {"rig.toml": '[rig]\nrobot = "dynamixel"\nport = "virtual-rig/servos"\nencoder_port = "virtual-rig/encoder"\n'},
     ["[rig].port: the servo bus port virtual-rig/servos does not exist", "hilgait virtual-bus --link virtual-rig"]),
    ("out-unmakeable", ["dry-run", "--out", "/proc/nope/x"], {}, ["--out /proc/nope/x: cannot make the session folder"]),
]


def _fill(text: str, d: str) -> str:
    return text.replace("{d}", d)


@pytest.mark.parametrize(("argv", "files", "words"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line(argv, files, words, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    for name, content in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(_fill(content, str(tmp_path)))
    argv = [_fill(a, str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    command = " ".join(argv[:2]) if argv[0] in ("twin", "calibrate", "synth", "bench") and not argv[1].startswith("-") else argv[0]
    assert err.startswith(f"hilgait {command}: error: ") and err.count("\n") == 1, err  # 'hilgait twin fit: error:', not 'hilgait twin:'

    for w in words:
        assert w in err, f"{w!r} not in {err!r}"
    assert "Traceback" not in err
    if "--out" in argv and argv[argv.index("--out") + 1] == "s":
        assert not (tmp_path / "s").exists()  # refused before the session folder was made


@pytest.fixture(scope="module")
def newer_journal(tmp_path_factory):
    """A session folder whose journal says it is schema version 99 (written by a newer hilgait)."""
    folder = tmp_path_factory.mktemp("newer") / "session"
    tiny = ["--morphology", "nofoot", "--optimizer", "random", "--pop", "4", "--gens", "1", "--periods", "1", "--warmup", "0", "--workers", "1"]
    assert main(["evolve", *tiny, "--out", str(folder)]) == 0
    db = sqlite3.connect(folder / JOURNAL)
    db.execute("PRAGMA user_version = 99")
    db.commit()
    db.close()
    return folder


@pytest.mark.parametrize("command", [["report"], ["evolve", "--resume"], ["evolve", "--seed-from"]], ids=lambda c: " ".join(c))
def test_a_journal_of_a_newer_schema_names_both_versions(command, newer_journal, tmp_path, capsys) -> None:
    argv = [*command, str(newer_journal)] + (["--out", str(tmp_path / "s")] if "--seed-from" in command else [])
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "schema version 99" in err and f"versions up to {SCHEMA_VERSION}" in err, err
    assert "Traceback" not in err


REFUSED = [["evolve", "--workers", "0"], ["demo", "--workers", "0"], ["study", "--workers", "0"], ["evolve", "--pop", "2"], ["evolve", "--config", "rig.toml"]]


@pytest.mark.parametrize("argv", REFUSED, ids=" ".join)
def test_a_refused_session_leaves_no_folder(argv, tmp_path, monkeypatch, capsys) -> None:
    """Bad settings are refused before the session folder exists, so the next run may use the same --out."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "rig.toml").write_text("[session]\npopp = 4\n")
    assert main([*argv, "--out", "s"]) == 2
    assert not (tmp_path / "s").exists()


def test_a_session_for_another_robot_than_the_linked_virtual_rig_is_refused(tmp_path, monkeypatch, capsys) -> None:
    """virtual-bus --link DIR says which robot the stand-in is: static and active both have six servos, nothing else would tell."""
    monkeypatch.chdir(tmp_path)
    rig = tmp_path / "virtual-rig"
    rig.mkdir()
    for name in ("servos", "encoder"):
        (rig / name).symlink_to("/dev/null")  # a live pty in a rehearsal; any device that exists here
    (rig / "virtual-rig.json").write_text('{"morphology": "active"}\n')
    (tmp_path / "rig.toml").write_text('[rig]\nrobot = "dynamixel"\nmorphology = "static"\nport = "virtual-rig/servos"\nencoder_port = "virtual-rig/encoder"\n')
    assert main(["evolve", "--config", "rig.toml", "--out", "s"]) == 2
    err = capsys.readouterr().err
    assert "[rig].port virtual-rig/servos is a virtual rig of the active robot, the session is for the static robot" in err
    assert "hilgait virtual-bus --morphology static --link virtual-rig" in err and err.count("\n") == 1
    assert not (tmp_path / "s").exists()
