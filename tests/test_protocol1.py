"""Protocol 1.0 codec against the byte strings in the ROBOTIS Protocol 1.0 e-manual's examples."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.morphology import AX18_TICK_RAD
from hilgait.robot import ax18
from hilgait.robot.errors import ErrorBits, ServoFault
from hilgait.robot.protocol1 import (
    ACTION,
    BROADCAST_ID,
    PING,
    READ,
    REG_WRITE,
    RESET,
    SYNC_WRITE,
    WRITE,
    PacketParser,
    check_status,
    decode,
    encode,
    sync_write_params,
)

H = bytes.fromhex

MANUAL = [
    # (id, instruction or error, params, packet) -- e-manual Protocol 1.0 examples
    (1, PING, b"", H("ff ff 01 02 01 fb")),  # ping ID 1
    (1, 0, b"", H("ff ff 01 02 00 fc")),  # its status: no error
    (1, READ, H("2b 01"), H("ff ff 01 04 02 2b 01 cc")),  # read internal temperature
    (1, 0, H("20"), H("ff ff 01 03 00 20 db")),  # status: 32 C
    (BROADCAST_ID, WRITE, H("03 01"), H("ff ff fe 04 03 03 01 f6")),  # set ID to 1 by broadcast
    (0, RESET, b"", H("ff ff 00 02 06 f7")),  # factory reset ID 0
    (BROADCAST_ID, ACTION, b"", H("ff ff fe 02 05 fa")),
    (1, REG_WRITE, H("1e f4 01"), H("ff ff 01 05 04 1e f4 01 e2")),  # registered goal 500
]


@pytest.mark.parametrize("servo_id,code,params,raw", MANUAL)
def test_encode_and_decode_match_the_manual(servo_id, code, params, raw) -> None:
    assert encode(servo_id, code, params) == raw
    p = decode(raw)
    assert (p.id, p.code, p.params) == (servo_id, code, params)


def test_sync_write_example_from_the_manual() -> None:
    # Goal position and speed for IDs 0..3 in one broadcast packet.
    data = {0: H("10 00 50 01"), 1: H("20 02 60 03"), 2: H("30 00 70 01"), 3: H("20 02 80 03")}
    raw = encode(BROADCAST_ID, SYNC_WRITE, sync_write_params(0x1E, 4, data))
    assert raw == H("ff ff fe 18 83 1e 04 00 10 00 50 01 01 20 02 60 03 02 30 00 70 01 03 20 02 80 03 12")


def test_decode_names_what_is_wrong() -> None:
    with pytest.raises(ValueError, match="checksum"):
        decode(H("ff ff 01 02 01 fa"))
    with pytest.raises(ValueError, match="length"):
        decode(H("ff ff 01 04 02 2b cc"))
    with pytest.raises(ValueError, match="FF FF"):
        decode(H("fe ff 01 02 01 fb"))


def test_parser_skips_garbage_and_keeps_partial_packets() -> None:
    parser = PacketParser()
    stream = H("00 13 ff") + MANUAL[0][3] + MANUAL[2][3][:5]
    packets = parser.feed(stream)
    assert [(p.id, p.code) for p in packets] == [(1, PING)]
    packets = parser.feed(MANUAL[2][3][5:] + H("ff ff 01 02 01 00"))
    assert [(p.id, p.code, p.params, p.checksum_ok) for p in packets] == [(1, READ, H("2b 01"), True), (1, PING, b"", False)]


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 253), st.integers(0, 255), st.binary(max_size=40), st.binary(max_size=8))
def test_parser_round_trips_any_packet(servo_id, code, params, junk) -> None:
    junk = junk.replace(b"\xff", b"")
    raw = encode(servo_id, code, params)
    packets = PacketParser().feed(junk + raw)
    assert packets == [decode(raw)]


def test_status_error_bits_become_a_named_fault() -> None:
    check_status(3, 0)
    with pytest.raises(ServoFault) as info:
        check_status(3, 0x24)
    assert info.value.id == 3
    assert info.value.bits == ErrorBits.OVERHEATING | ErrorBits.OVERLOAD
    assert "overheating" in str(info.value) and "overload" in str(info.value)


def test_tick_conversions_are_paired() -> None:
    assert ax18.rad_to_ticks(0.0) == 512
    assert ax18.ticks_to_rad(512 + 100) == pytest.approx(100 * AX18_TICK_RAD)
    ticks = np.arange(0, 1024)
    assert (ax18.rad_to_ticks(ax18.ticks_to_rad(ticks)) == ticks).all()
    assert ax18.rad_to_ticks(10.0) == 1023 and ax18.rad_to_ticks(-10.0) == 0
    raw = np.array([0, 5, 1023, 1024 + 5, 2047])
    assert (ax18.rad_s_to_speed_raw(ax18.speed_raw_to_rad_s(raw)) == np.where(raw == 1024, 0, raw)).all()
    assert ax18.speed_raw_to_rad_s(1024 + 10) == pytest.approx(-10 * 0.111 * 2 * np.pi / 60)
    assert ax18.load_raw_to_nm(1023) == pytest.approx(1.8)
    assert ax18.nm_to_load_raw(-0.9) == 1024 + 512
    assert ax18.baud_register(1_000_000) == 1 and ax18.baud_from_register(1) == 1_000_000
    with pytest.raises(ValueError, match="choose one of"):
        ax18.baud_register(123)


def test_control_table_matches_the_ax18_manual() -> None:
    r = ax18.REG
    assert (r["model_number"].address, r["model_number"].default) == (0, 18)
    assert (r["return_delay_time"].address, r["return_delay_time"].default) == (5, 250)
    assert (r["goal_position"].address, r["goal_position"].size) == (30, 2)
    assert (r["present_temperature"].address, r["shutdown"].default) == (43, 0x24)
    assert r["torque_enable"].address == 24 and not r["torque_enable"].eeprom and r["ccw_angle_limit"].eeprom
