"""The hub encoder: line protocol, and the pyserial reader over a real pty against the virtual encoder."""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.robot.encoder import WRAP, HubEncoder, StaleOdometry, format_line, parse_line, wrap_delta
from hilgait.sim_twin.virtual_encoder import VirtualEncoder

CPL = 2400.0


class ManualClock:
    """Host time set by the test, so the reader's timestamps are the track's."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


def drain(enc: HubEncoder, want: int, timeout: float = 0.05) -> list:
    """Poll until ``want`` more lines arrived (a pty hands bytes over asynchronously), or ``timeout``."""
    out: list = []
    seen = enc.stats.lines + enc.stats.garbage
    end = time.monotonic() + timeout
    while True:
        out += enc.poll()
        if enc.stats.lines + enc.stats.garbage - seen >= want or time.monotonic() > end:
            return out
        time.sleep(0.0002)


def test_crc_is_crc8_smbus() -> None:
    from hilgait.robot.encoder import crc8

    assert crc8(b"123456789") == 0xF4  # the published check value the firmware must match


@settings(max_examples=200, deadline=None)
@given(st.integers(0, WRAP - 1), st.integers(-(2**31), 2**31 - 1))
def test_line_round_trips(t_us: int, count: int) -> None:
    line = format_line(t_us, count)
    assert len(line) == 22 and line.endswith(b"\n")
    assert parse_line(line) == (t_us, count % WRAP)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, WRAP - 1), st.integers(0, WRAP - 1), st.integers(1, 18), st.integers(1, 255))
def test_any_single_byte_corruption_or_truncation_is_rejected(t_us: int, count: int, pos: int, flip: int) -> None:
    line = bytearray(format_line(t_us, count))
    line[pos] ^= flip
    assert parse_line(bytes(line)) is None
    assert parse_line(format_line(t_us, count)[:pos]) is None


@settings(max_examples=200, deadline=None)
@given(st.integers(0, WRAP - 1), st.integers(-(2**31) + 1, 2**31 - 1))
def test_wrap_delta_undoes_modular_counting(old: int, step: int) -> None:
    assert wrap_delta((old + step) % WRAP, old) == step


def test_bad_counts_per_lap_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="counts_per_lap"):
        HubEncoder("/dev/null", counts_per_lap=0.0)


def run_track(venc: VirtualEncoder, enc: HubEncoder, clock: ManualClock, t0: float, t1: float, yaw, tick: float = 0.01) -> list:
    """Step the virtual encoder and the reader together over [t0, t1]; return the samples read."""
    got = []
    for k in range(round((t1 - t0) / tick) + 1):
        t = t0 + k * tick
        sent = venc.lines_sent
        venc.on_tick(t, yaw(t), 0.0)
        clock.t = t + 0.0005
        got += drain(enc, venc.lines_sent - sent)
    return got


def test_reader_survives_counter_and_clock_wrap_and_garbage() -> None:
    # Start both counters just below 2^32 so they wrap in the first second, and corrupt 10% of lines.
    venc = VirtualEncoder(CPL, rate_hz=250, start_count=WRAP - 700, start_t_us=WRAP - 300_000, garbage_rate=0.1, seed=3)
    clock = ManualClock()
    enc = HubEncoder(venc.port, CPL, clock=clock)
    try:
        yaw = lambda t: 2.0 * t - 0.3 * math.sin(3 * t)  # noqa: E731  ~2 laps in 6 s, wobbling speed
        got = run_track(venc, enc, clock, 0.0, 6.0, yaw)
        assert enc.stats.garbage > 50 and enc.stats.lines > 1200
        assert all(s.epoch == 0 for s in got)
        q = 2 * math.pi / CPL
        # Opening the port flushes its input, so the first sample is not at t = 0, and the
        # host-clock mapping settles within the first samples; from then on increments match the truth.
        ref = got[25]
        errors = [abs((s.angle - ref.angle) - (yaw(s.t) - yaw(ref.t))) for s in got[25:]]
        assert max(errors) <= 1.5 * q
        # Timestamps follow the device clock through its wrap: steps of whole 4 ms samples (garbage lost),
        # give or take the host-clock mapping's jitter (tens of us) once it has settled.
        steps = [(b.t - a.t) / 0.004 for a, b in zip(got[20:], got[21:])]
        assert all(round(k) >= 1 and abs(k - round(k)) < 0.05 for k in steps)
        reading = enc.read()
        assert reading.arc == pytest.approx(0.55 * reading.angle)
        assert reading.sigma == pytest.approx(0.55 * q / math.sqrt(12))
    finally:
        enc.close()
        venc.close()


def test_reader_reconnects_after_replug_and_reanchors_after_board_reset(tmp_path) -> None:
    venc = VirtualEncoder(CPL, rate_hz=250, link=tmp_path / "hub_encoder", seed=1)
    clock = ManualClock()
    enc = HubEncoder(venc.port, CPL, clock=clock, reconnect_s=0.05)
    yaw = lambda t: 1.5 * t  # noqa: E731
    q = 2 * math.pi / CPL
    try:
        got = run_track(venc, enc, clock, 0.0, 1.0, yaw)
        ref = got[25]
        moved = lambda s, f=yaw: (s.angle - ref.angle) - (f(s.t) - yaw(ref.t))  # noqa: E731  error of the increment
        assert abs(moved(got[-1])) <= 1.5 * q
        # Cable pulled and plugged back, the board kept running: the count continues.
        venc.replug(reset=False)
        got = run_track(venc, enc, clock, 1.01, 2.0, yaw)
        assert enc.stats.reconnects == 1 and enc.stats.epochs == 0
        assert abs(moved(got[-1])) <= 1.5 * q
        # The board reset while the robot stood still for 0.3 s: a new epoch anchored at the last angle.
        venc.replug(reset=True)
        hold = lambda t: yaw(2.0) if t < 2.3 else yaw(2.0) + 1.5 * (t - 2.3)  # noqa: E731
        got = run_track(venc, enc, clock, 2.01, 3.0, hold)
        assert enc.stats.reconnects == 2 and enc.stats.epochs == 1
        assert got[-1].epoch == 1
        assert abs(moved(got[-1], hold)) <= 3 * q
    finally:
        enc.close()
        venc.close()


def test_silent_stream_is_stale_then_recovers() -> None:
    venc = VirtualEncoder(CPL, rate_hz=250, dropouts=[(1.0, 1.5)])
    clock = ManualClock()
    enc = HubEncoder(venc.port, CPL, clock=clock, stale_s=0.1)
    try:
        with pytest.raises(StaleOdometry, match="no sample yet"):
            enc.read()
        first = run_track(venc, enc, clock, 0.0, 1.3, lambda t: t)[25]
        with pytest.raises(StaleOdometry, match="stale"):
            enc.read()
        run_track(venc, enc, clock, 1.31, 2.0, lambda t: t)
        assert enc.read().angle - first.angle == pytest.approx(2.0 - first.t, abs=0.005)
    finally:
        enc.close()
        venc.close()
