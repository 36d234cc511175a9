"""The rig-side commands end to end against the virtual AX-18 bus (a real pty, the real SDK),
in real time: ``doctor``, ``scan``, ``calibrate joints``, ``virtual-bus``, ``play --robot dynamixel``,
and the dry run's live operator view in a pseudo-terminal (its panel, and ``a`` to abort)."""

from __future__ import annotations

import fcntl
import math
import os
import pty
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from dataclasses import replace
from pathlib import Path

import pytest

from hilgait.calibration.file import load_calibration
from hilgait.cli import main
from hilgait.morphology import AX18_TICK_RAD as TICK_RAD
from hilgait.morphology import morphology
from hilgait.robot.jointmap import default_joint_map
from hilgait.sim_twin.faults import Faults
from hilgait.sim_twin.pty_rig import start_rig
from hilgait.trials.session.journal import Journal

pytestmark = pytest.mark.realtime

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def _problems(out: str) -> list[str]:
    return [line[len("- fix: "):] for line in out.splitlines() if line.startswith("- fix: ")]


def _unless_busy(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``main(argv)`` and what it printed; a verdict of a host too busy to serve the virtual bus in real time ("the bus is
    too slow", as it should say) is waited for and the command run again, as an operator would, up to 4 times."""
    for _ in range(4):
        code = main(argv)
        said = capsys.readouterr()
        if code == 0 or "too slow" not in said.out + said.err:
            break
        time.sleep(5.0)
    return code, said.out


def test_doctor_passes_a_factory_fresh_bus_and_notes_what_the_driver_sets_itself(capsys) -> None:
    """Factory-fresh servos: return delay 500 us and full angle limits; the driver writes both on start, so nothing to fix.
    Real time on a pty: a busy host's "bus too slow" is waited for (``_unless_busy``)."""
    with start_rig("active") as rig:
        code, out = _unless_busy(["doctor", "--port", rig.port], capsys)
        assert code == 0, out
        notes = [line for line in out.splitlines() if line.startswith("- note")]
        names = ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")
        for i, name in enumerate(names, 1):
            assert any(f"servo {i} ({name}): return delay 500 us" in n for n in notes), out
            assert any(f"servo {i} ({name}): angle limits 0..1023 ticks" in n for n in notes), out
        assert "bus: a read takes" in out and "ready (nothing to fix)" in out
        code, out = _unless_busy(["play", "--robot", "dynamixel", "--port", rig.port, "--periods", "1", "--warmup", "0"], capsys)
        assert code == 0 and "joint tracking RMS" in out, out
        assert not any(rig.truth().torque)  # torque off after the gait
        code, out = _unless_busy(["doctor", "--port", rig.port], capsys)
        assert code == 0, out
        assert "- note" not in out and f"{rig.port}: ready (nothing to fix)" in out


def test_doctor_and_play_refuse_a_hot_servo_and_a_flat_battery(capsys) -> None:
    with start_rig("active", faults=Faults(heat=(2, 66.0), voltage=10.0)) as rig:
        assert main(["doctor", "--port", rig.port]) == 1
        problems = _problems(capsys.readouterr().out)
        assert any(p.startswith("servo 3 (left_ankle): ") and "above 60 C: let it cool to 50 C" in p for p in problems), problems
        assert sum("supply 10.0 V outside" in p for p in problems) == 6
        assert main(["play", "--robot", "dynamixel", "--port", rig.port, "--periods", "1", "--warmup", "0"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("hilgait play: error: refusing to start: servo 3") and "\n" not in err
        assert not any(rig.truth().torque)


def test_scan_lists_the_servos_with_model_and_health(capsys) -> None:
    with start_rig("nofoot") as rig:
        assert main(["scan", "--port", rig.port, "--ids", "0-10"]) == 0
        header, *rows = capsys.readouterr().out.splitlines()
        assert header.split()[:3] == ["id", "model", "fw"]
        assert [int(r.split()[0]) for r in rows] == [1, 2, 4, 5]  # nofoot: no ankle servos
        assert all(r.split()[1] == "18" and r.split()[-1] == "off" for r in rows)  # AX-18A, torque off
        assert main(["scan", "--port", rig.port, "--ids", "20-24"]) == 2
        assert "no servo answered" in capsys.readouterr().err


def test_calibrate_joints_recovers_a_horn_mounted_off_zero(tmp_path: Path, capsys) -> None:
    """The virtual servo of the left knee is mounted 17 ticks off; held in a known pose, calibrate measures it."""
    active = morphology("active")
    mounted = default_joint_map(active)
    off = 17
    mounted = replace(mounted, joints=tuple(replace(j, zero_offset_ticks=off) if j.name == "left_knee" else j for j in mounted.joints))
    out = tmp_path / "calibration.toml"
    with start_rig("active", joint_map=mounted) as rig:
        pose = ",".join(repr(q) for q in rig.truth().q)
        assert main(["calibrate", "joints", "--port", rig.port, "--pose", pose, "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        assert printed.splitlines()[-1] == f"-> {out}"
        assert main(["calibrate", "joints", "--port", rig.port, "--out", str(tmp_path / "other.toml")]) == 2  # not held in the zero pose
        err = capsys.readouterr().err.strip()
        assert "is the robot in the known pose" in err and "\n" not in err
    joints = load_calibration(out).joints
    assert joints is not None and joints.names == active.joint_names
    for name, offset in zip(joints.names, joints.offsets):
        expected = off * TICK_RAD if name == "left_knee" else 0.0
        assert abs(abs(offset) - expected) <= TICK_RAD, (name, math.degrees(offset))
    assert not (tmp_path / "other.toml").exists()


def test_virtual_bus_serves_a_bus_until_sigterm(capsys) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hilgait", "virtual-bus", "--morphology", "static"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().strip()
        assert port.startswith("/dev/pts/"), (port, proc.stderr.read() if proc.poll() is not None else "")
        assert proc.stdout.readline().startswith(f"virtual rig: static, 6 AX-18As on {port}, hub encoder on /dev/pts/")
        assert main(["scan", "--port", port, "--ids", "1-6"]) == 0
        assert len(capsys.readouterr().out.splitlines()) == 7
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    assert proc.returncode == 0


def _in_terminal(argv: list[str], until: float, on_output) -> tuple[int, str]:  # noqa: ANN001
    """Run ``hilgait argv`` with a pseudo-terminal as stdin, stdout and stderr (120 x 50);
    ``on_output(text so far, write)`` may type keys. Returns the exit code and the text
    without escape codes; the terminal must be given back in the mode it was in."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 120, 0, 0))
    before = termios.tcgetattr(slave)[3]
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "hilgait", *argv], stdin=slave, stdout=slave, stderr=slave, env={**env, "TERM": "xterm-256color", "PYTHONUNBUFFERED": "1"},
        start_new_session=True,
    )
    raw = b""
    try:
        deadline = time.monotonic() + until
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                raw += os.read(master, 1 << 16)
                on_output(ANSI.sub("", raw.decode(errors="replace")), lambda keys: os.write(master, keys))
            elif proc.poll() is not None:
                break
        code = proc.wait(timeout=10)
        after = termios.tcgetattr(slave)[3]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(slave)
        os.close(master)
    assert after & (termios.ICANON | termios.ECHO) == before & (termios.ICANON | termios.ECHO)  # the terminal is given back as it was
    return code, ANSI.sub("", raw.decode(errors="replace"))


def test_the_live_view_shows_generation_servos_and_keys_and_a_aborts_with_the_resume_hint(tmp_path: Path) -> None:
    out = tmp_path / "dry"
    pressed: list[float] = []

    def operator(text: str, write) -> None:  # noqa: ANN001
        under_way = "walking" in text or "moving into the start pose" in text  # a trial, from its move into the start pose
        if not pressed and "keys:" in text and under_way:  # the panel is up and a trial is running
            write(b"a")
            pressed.append(time.monotonic())

    # Five generations, not one: on simulated time a 2-period trial takes a fraction of a second of wall time, so the
    # key (read by the live view's own thread) can land after a one-generation session's last trial; the behaviour
    # asserted is that the abort ends the session before its end, with its journal kept, not how many trials it took.
    code, text = _in_terminal(["dry-run", "--pop", "4", "--gens", "5", "--periods", "2", "--warmup", "0", "--out", str(out)], 240, operator)
    assert pressed, text[-2000:]
    assert code == 2, text[-2000:]
    panel = text[: text.rfind("keys:")]
    for words in ("generation", "1/5", "trial", "phase", "distance", "servos", "left_hip", "right_ankle", "battery", "[a] abort"):
        assert words in panel, words
    said = " ".join(text.split())  # the error line, however the terminal broke it
    assert f"hilgait dry-run: error: aborted by the operator; session kept in {out}: continue with hilgait evolve --resume {out}" in said
    with Journal.open(out) as journal:
        assert journal.count_trials()[0] < 20 and len(journal.generations()) < 5  # stopped before the session's end
