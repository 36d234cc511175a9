"""pypot 5.0.2, a peer Dynamixel library, as a client of the virtual AX-18 bus (issue 13, section 5).

Why a pypot run lost its SYNC_WRITEs: pypot's ``DxlIO`` calls pyserial's ``reset_output_buffer()``
(``tcflush(TCOFLUSH)``) before every packet. On a USB adapter that discards nothing: ``write()`` has
already handed the bytes to the USB host. On a pty it discards whatever the kernel has not yet moved
from the slave to the master (a workqueue hop: tens of microseconds on an idle machine, milliseconds
on a loaded one), and a SYNC_WRITE has no reply, so pypot's next flush follows it by 15-30 us. Those
bytes never reach the virtual bus, or any pty emulator. The bus itself is a byte-stream parser that
applies each packet when its last byte arrives, whatever the chunking (first test).

So the client below runs pypot's own traffic, and in mode ``usb`` makes ``reset_output_buffer`` do
what it does on a USB adapter after a complete write: nothing. In mode ``stock`` it is pypot as
installed: every read is answered, and only reply-less packets can go missing.

pypot comes from its own venv, ``.venv-pypot/`` (tests/pypot_venv.py: ``pip install --no-deps``, pinned to this
venv's pyserial and numpy; pypot's Dynamixel IO imports only those).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from pypot_venv import build

from hilgait.robot.protocol1 import BROADCAST_ID, READ, SYNC_WRITE, PacketParser, decode, encode, sync_write_params
from hilgait.sim_twin.pty_rig import RigTruth, start_rig
from hilgait.sim_twin.virtual_bus import VirtualBus

IDS = list(range(1, 7))
RUNS = 3  # fresh rigs in usb mode, each with no packet lost (a rig start is ~1.5 s of real time)

CLIENT = '''
import json
import sys
import time

import serial

ids = list(range(1, 7))
port, mode = sys.argv[1], sys.argv[2]
if mode == "usb":  # a USB adapter has sent every byte write() took: TCOFLUSH after it discards nothing
    serial.Serial.reset_output_buffer = lambda self: None
import pypot.dynamixel as dxl  # noqa: E402

out = {}
with dxl.DxlIO(port, baudrate=1000000, timeout=0.25, use_sync_read=False) as io:  # issue: 0.05; a loaded 2-core host can stall a round trip longer
    out["scan"] = io.scan(range(1, 9))
    out["models"] = list(io.get_model(ids))
    out["position_deg"] = list(io.get_present_position(ids))
    out["position_ticks"] = list(io.get_present_position(ids, convert=False))
    out["angle_limit_deg"] = [list(x) for x in io.get_angle_limit(ids)]
    out["temperature_c"] = list(io.get_present_temperature(ids))
    out["voltage_v"] = list(io.get_present_voltage(ids))
    out["return_delay_us_before"] = list(io.get_return_delay_time(ids))
    io.set_return_delay_time({i: 0 for i in ids})  # SYNC_WRITE to EEPROM address 5, 1 byte each
    out["return_delay_us_after"] = list(io.get_return_delay_time(ids))
    io.set_compliance_margin({i: (2, 2) for i in ids})
    io.set_compliance_slope({i: (64, 64) for i in ids})
    out["compliance"] = [list(m) + list(s) for m, s in zip(io.get_compliance_margin(ids), io.get_compliance_slope(ids))]
    io.enable_torque(ids)
    out["torque_on"] = list(io.is_torque_enabled(ids))
    io.set_goal_position({i: p + 10 for i, p in zip(ids, out["position_ticks"])}, convert=False)
    out["goal_ticks"] = list(io.get_goal_position(ids, convert=False))
    time.sleep(0.5)
    out["position_ticks_after"] = list(io.get_present_position(ids, convert=False))
    io.disable_torque(ids)
print(json.dumps(out))
'''
READS = 7 * 6 + 6 * 6  # per servo: 7 reads before the first write (model ... return delay), 6 after
PINGS = 8  # scan(1..8): IDs 7 and 8 stay silent
SYNC_WRITES = 6  # return delay, margin, slope, torque on, goals, torque off


@pytest.fixture(scope="module")
def pypot_python() -> Path:
    """The python of ``.venv-pypot`` (tests/pypot_venv.py), built on first use when ``make test`` has not built it."""
    return build()


def _run_pypot(python: Path, script: Path, mode: str) -> tuple[dict, RigTruth]:
    with start_rig("static") as rig:
        done = subprocess.run([str(python), str(script), rig.port, mode], capture_output=True, text=True, timeout=60)
        truth = rig.truth()
    assert done.returncode == 0, f"pypot client ({mode}) failed:\n{done.stderr}"
    return json.loads(done.stdout), truth


def test_bus_applies_pypots_sync_write_before_the_next_read_however_the_bytes_are_chunked() -> None:
    """pypot's set_return_delay_time then get_return_delay_time, cut at every byte and all in one chunk."""
    stream = encode(BROADCAST_ID, SYNC_WRITE, sync_write_params(5, 1, {i: b"\x00" for i in IDS}))
    stream += b"".join(encode(i, READ, bytes((5, 1))) for i in IDS)
    cuts = [[stream[:k], stream[k:]] for k in range(1, len(stream))] + [[stream], [bytes((b,)) for b in stream]]
    for chunks in cuts:
        bus = VirtualBus(tuple(IDS))
        replies = [raw for chunk in chunks for _, raw in bus.receive(chunk, 0.0)]
        assert [decode(raw).params for raw in replies] == [b"\x00"] * 6, chunks
        assert [decode(raw).id for raw in replies] == IDS
        assert bus.stats["packets"] == 7


def test_parser_keeps_a_split_header_and_skips_garbage() -> None:
    packets = encode(1, READ, bytes((5, 1))) + encode(2, READ, bytes((5, 1)))
    parser = PacketParser()
    got = [p.id for chunk in (b"\x00\x13\xff", b"\xff\x01", packets[3:9], packets[9:]) for p in parser.feed(chunk)]
    assert got == [1, 2]


@pytest.mark.realtime
def test_pypot_drives_the_virtual_bus_in_fresh_rigs(pypot_python: Path, tmp_path: Path) -> None:
    script = tmp_path / "pypot_client.py"
    script.write_text(CLIENT)
    for mode in ["stock"] + ["usb"] * RUNS:
        out, truth = _run_pypot(pypot_python, script, mode)
        assert out["scan"] == IDS
        assert out["models"] == ["AX-18"] * 6
        assert all(-150.0 <= d <= 150.0 for d in out["position_deg"]) and all(0 <= t <= 1023 for t in out["position_ticks"])
        assert out["angle_limit_deg"] == [[-150.0, 150.0]] * 6
        assert out["temperature_c"] == [25.0] * 6 and out["voltage_v"] == [12.0] * 6
        assert out["return_delay_us_before"] == [500] * 6
        assert truth.stats["replies"] == PINGS - 2 + READS  # every read answered, in either mode
        lost = PINGS + READS + SYNC_WRITES - truth.stats["packets"]
        if mode == "stock":  # only reply-less packets can vanish in the pty (see the module docstring)
            assert 0 <= lost <= SYNC_WRITES
            print(f"stock pypot: {lost} of {SYNC_WRITES} SYNC_WRITEs discarded by its TCOFLUSH before the bus saw them")
            continue
        assert lost == 0
        assert out["return_delay_us_after"] == [0] * 6
        assert out["compliance"] == [[2, 2, 64, 64]] * 6
        assert out["torque_on"] == [True] * 6
        goals = [t + 10 for t in out["position_ticks"]]
        assert out["goal_ticks"] == goals and list(truth.goal_ticks) == goals
        assert all(abs(a - g) <= 3 for a, g in zip(out["position_ticks_after"], goals)), out["position_ticks_after"]
        assert truth.torque == (False,) * 6
