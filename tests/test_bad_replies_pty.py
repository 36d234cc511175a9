"""Bad replies on the pty path: the driver (real dynamixel-sdk, pyserial, a pty) against virtual AX-18As in another
process that spoil chosen replies, one test per kind; and the CLI session that meets them in ``torque_on``.

The loopback matrix (tests/test_bad_replies.py) spoils every request of every driver call; here each kind is
delivered by a real serial port once (the driver retries: the call succeeds with the true values) and on every
read of one servo (a one-line ``BusError`` and torque off, or, for the harmless kinds, the true values).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bad_bus import bad_bus

from hilgait.calibration.file import Calibration, HubCal, save_calibration
from hilgait.morphology import morphology
from hilgait.robot.dynamixel import PAUSE_S, DynamixelRobot
from hilgait.robot.errors import BusError
from hilgait.robot.jointmap import default_joint_map
from hilgait.robot.protocol1 import READ
from hilgait.robot.servo_bus import Bus
from hilgait.sim_twin.bad_replies import KINDS, BadReply
from hilgait.trial.outcome import Invalid
from hilgait.trials.app.hardware import ENCODER_COUNTS_PER_LAP
from hilgait.trials.session.journal import Journal

pytestmark = pytest.mark.realtime  # a pty served by another process, in real time

ACTIVE = morphology("active")
PRESENT = [500 + 7 * k for k in range(6)]  # ticks: the servos' present positions (no physics: they stay)
ARGS = {"cut": 5, "length": 3, "id": 2, "checksum": 0, "extra": 0xFF, "lead": 0xFF, "stale": 0, "trail": 0}
HARMLESS = ("extra", "lead", "trail")  # the reply itself arrives whole and clean: nothing to retry


def test_every_kind_has_a_pty_case() -> None:
    assert set(ARGS) == set(KINDS)


@pytest.mark.parametrize("kind", KINDS)
def test_a_bad_reply_on_the_pty_is_retried_once_and_is_a_bus_error_every_time(kind: str) -> None:
    arg = ARGS[kind]
    once = BadReply(kind, arg, READ, servo_id=3, address=0)  # servo 3's model-number read, inside verify's ping
    with bad_bus([once], present=PRESENT) as server:
        robot = DynamixelRobot(server.port, ACTIVE, read_speed_load=True, margin_ms=20.0)
        expected = default_joint_map(ACTIVE).to_rad(np.array(PRESENT))
        with robot:
            assert server.spoiled() == 1 and server.torque().all()
            server.add(BadReply(kind, arg, READ, servo_id=3, address=36, times=1))  # one position read
            assert np.allclose(robot.read().position, expected, atol=1e-12)
            server.add(BadReply(kind, arg, READ, servo_id=3, address=36, times=0))  # every read of servo 3's present values
            if kind in HARMLESS:
                time.sleep(PAUSE_S)  # a read this long after the last reads every servo, not the tick loop's share
                assert np.allclose(robot.read().position, expected, atol=1e-12)
                assert np.allclose(robot.telemetry().temperature_c, 30.0)
            else:
                with pytest.raises(BusError) as info:
                    robot.telemetry()
                message = str(info.value)
                assert "\n" not in message and "servo 3" in message and message.startswith(server.port)
        assert not server.torque().any()


def test_stale_bytes_waiting_before_a_broadcast_are_not_read_as_the_next_reply() -> None:
    """A clean copy of a reply with other data, left in the receive buffer: the sync write's flush drops it."""
    with bad_bus([BadReply("trail", 0, READ, servo_id=1, address=36)], present=PRESENT) as server:
        bus = Bus(server.port)
        bus.open()
        try:
            first = bus.read(1, 36, 2)
            bus.sync_write(25, 1, dict.fromkeys(range(1, 7), 0))  # LED off on every servo: a broadcast, no reply
            again = bus.read(1, 36, 2)  # the stale copy says 500 ^ 0x5555 if it were read
        finally:
            bus.close()
        assert server.spoiled() == 1
    assert first == again == PRESENT[0]


def _rig_config(tmp_path: Path, port: str, encoder_port: str) -> Path:
    cal = tmp_path / "calibration.toml"
    save_calibration(Calibration(hub=HubCal(counts_per_lap=ENCODER_COUNTS_PER_LAP)), cal)
    config = tmp_path / "rig.toml"
    config.write_text(
        f'[rig]\nrobot = "dynamixel"\nmorphology = "active"\nport = "{port}"\nencoder_port = "{encoder_port}"\n'
        f'calibration = "{cal}"\nreply_margin_ms = 20.0\n[session]\noptimizer = "random"\npop = 2\ngens = 1\nperiods = 2\n'
        "warmup_periods = 1\nmove_s = 0.5\nreference_every = 0\nrewalk = 0\n"
    )
    return config


def test_a_session_whose_torque_on_meets_bad_replies_records_bus_lost_trials_and_ends_in_one_line_with_the_resume_command(tmp_path: Path) -> None:
    """Issue 21: a late PING status taken for the model-number read (the SDK's ping raised IndexError) ended the CLI in a traceback."""
    stale = BadReply("stale", 0, READ, servo_id=1, address=0, times=0)  # every model-number read of servo 1
    with bad_bus([stale], encoder_counts=ENCODER_COUNTS_PER_LAP) as server:
        assert server.encoder_port is not None
        out = tmp_path / "session"
        proc = subprocess.run(
            [sys.executable, "-m", "hilgait", "evolve", "--config", str(_rig_config(tmp_path, server.port, server.encoder_port)), "--no-live", "--out", str(out)],
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, capture_output=True, text=True, timeout=300,
        )
        assert not server.torque().any()
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    errors = [line for line in proc.stderr.splitlines() if line.startswith("hilgait")]
    assert len(errors) == 1 and f"hilgait evolve --resume {out}" in errors[0], proc.stderr
    with Journal.open(out) as journal:
        rows = journal.trial_rows()
    assert rows and all(not r["valid"] and r["invalid"] == Invalid.BUS_LOST and "no answer from [1]" in r["reason"] for r in rows), rows
