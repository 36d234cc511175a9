"""DynamixelRobot through the real dynamixel-sdk against the virtual AX-18 bus.

Most tests run on ``SimRig``: the byte-exact bus and the twin in this process behind a loopback port, on simulated
time (what they test is the driver and the servos' behaviour, not wall time), so they hold at any host load. One
test keeps the rig process on a pty: the OS serial path (pyserial, termios, replies crossing processes)."""

from __future__ import annotations

import numpy as np
import pytest
from dynamixel_sdk import PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome, genome_length
from hilgait.morphology import MORPHOLOGIES, morphology
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.errors import BusError, LoadStop, ServoFault, ThermalStop
from hilgait.robot.jointmap import default_joint_map
from hilgait.robot.latency import latency_advice
from hilgait.robot.servo_bus import Bus, scan
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.pty_rig import start_rig

ACTIVE = morphology("active")


@pytest.fixture
def rig():
    """A fresh in-process rig per test (simulated time): no state shared between tests."""
    with SimRig("active") as handle:
        yield handle


@pytest.fixture
def robot(rig):
    return DynamixelRobot(rig.port, ACTIVE, read_speed_load=True, clock=rig.clock)


def _wait(rig: SimRig, seconds: float) -> None:
    rig.clock.sleep_until(rig.clock.now() + seconds)


def _scan_finds_six_ax18s(bus: Bus) -> None:
    bus.open()
    try:
        found = scan(bus, range(0, 10))
    finally:
        bus.close()
    assert [s.id for s in found] == [1, 2, 3, 4, 5, 6]
    assert all(s.model == 18 and s.baud == 1_000_000 and s.voltage_v == 12.0 for s in found)


def test_scan_lists_six_ax18s(rig) -> None:
    _scan_finds_six_ax18s(Bus(rig.port))


@pytest.mark.realtime
def test_scan_lists_six_ax18s_on_a_pty() -> None:
    """Real time on purpose: the rig process on a pty, so the OS serial path (pyserial, termios) is tested too.
    A loaded host can stall the rig process for ms, so the replies get a 20 ms margin."""
    with start_rig("active") as handle:
        _scan_finds_six_ax18s(Bus(handle.port, margin_ms=20.0))


def test_configure_writes_eeprom_that_reads_back(robot, rig) -> None:
    with robot:
        assert all(rig.truth().torque)
    # Read the EEPROM back with a raw SDK session: return delay 0, limits from the joint map.
    port, ph = rig.port, PacketHandler(1.0)
    port.openPort()
    cw, ccw = default_joint_map(ACTIVE).tick_limits
    try:
        for k, i in enumerate(range(1, 7)):
            assert ph.read1ByteTxRx(port, i, 5)[0] == 0
            assert (ph.read2ByteTxRx(port, i, 6)[0], ph.read2ByteTxRx(port, i, 8)[0]) == (cw[k], ccw[k])
            assert ph.read1ByteTxRx(port, i, 24)[0] == 0  # torque off after exit
    finally:
        port.closePort()


def test_sync_write_moves_the_twin_and_reads_return_physics(robot, rig) -> None:
    pose = joint_trajectory(default_genome(ACTIVE), ACTIVE, np.zeros(1)).q[0]
    rig.reset(pose)
    target = pose + np.array([0.2, 0.1, -0.1, -0.2, 0.1, -0.1])
    with robot:
        robot.write(target)
        _wait(rig, 0.7)
        state = robot.read()
        truth = np.array(rig.truth().q)
    assert np.abs(truth - pose).min() > 0.03  # every joint moved
    assert np.abs(state.position - truth).max() < 0.02  # reads are the twin's angles (a few ticks)
    assert state.velocity.shape == state.effort.shape == (6,) and np.isfinite(state.effort).all()


def test_missing_servo_is_named(rig) -> None:
    from hilgait.robot.jointmap import JointMap, JointSpec

    jmap = default_joint_map(ACTIVE)
    wrong = JointMap("active", jmap.joints[:5] + (JointSpec("right_ankle", 9, 1, 0, jmap.joints[5].lower, jmap.joints[5].upper),))
    with pytest.raises(BusError, match=r"no answer from \[9\]"):
        with DynamixelRobot(rig.port, ACTIVE, wrong, retries=0, clock=rig.clock):
            pass


def test_dropped_and_corrupt_replies_are_retried(rig) -> None:
    robot = DynamixelRobot(rig.port, ACTIVE, read_speed_load=True, retries=6, clock=rig.clock)
    with robot:
        rig.inject(drop=0.1, corrupt=0.05)
        for _ in range(20):
            robot.read()
        stats = rig.truth().stats
        rig.inject(drop=0.0, corrupt=0.0)
    assert stats["dropped"] > 0 and stats["corrupted"] > 0  # the faults happened and every read still succeeded


def test_silent_bus_is_a_bus_error_and_torque_still_goes_off(robot, rig) -> None:
    with pytest.raises(BusError, match="no status packet|after"):
        with robot:
            rig.inject(silent=0.4)
            for _ in range(100):
                robot.read()
    assert not any(rig.truth().torque)


def test_overheating_servo_stops_the_trial_typed(robot, rig) -> None:
    with pytest.raises((ThermalStop, ServoFault)):
        with robot:
            rig.inject(heat=(2, 76.0))
            for _ in range(20):
                robot.read()
    assert not any(rig.truth().torque)
    rig.inject(heat=(2, 65.0))
    with pytest.raises(ThermalStop, match="refusing to start"):
        with robot:
            pass
    rig.inject(heat=(2, 30.0))


def test_bad_baud_is_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match="choose one of"):
        Bus("/dev/null", baud=123456)


def test_latency_timer_advice(tmp_path) -> None:
    (tmp_path / "ttyUSB0").mkdir()
    (tmp_path / "ttyUSB0" / "latency_timer").write_text("16\n")
    advice = latency_advice("/dev/ttyUSB0", tmp_path)
    assert "16 ms" in advice and "echo 1 | sudo tee" in advice and "99-hilgait-usb-serial.rules" in advice
    (tmp_path / "ttyUSB0" / "latency_timer").write_text("1\n")
    assert latency_advice("/dev/ttyUSB0", tmp_path) is None
    assert latency_advice("/dev/pts/3", tmp_path) is None


@pytest.mark.parametrize("name", MORPHOLOGIES)
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_no_goal_ever_leaves_the_limits(name, data) -> None:
    """Hypothesis over genomes (any reals, even far outside [0, 1]) and wild targets."""
    morph = morphology(name)
    robot = DynamixelRobot("/dev/null", morph)  # never opened: goal_ticks is the write path's only encoder
    cw, ccw = robot.joint_map.tick_limits
    genome = np.array(data.draw(st.lists(st.floats(-5, 5), min_size=genome_length(morph), max_size=genome_length(morph))))
    q = joint_trajectory(genome, morph, np.linspace(0.0, 1.0, 25)).q
    q = q + data.draw(st.floats(-10, 10))
    for row in q:
        ticks = robot.goal_ticks(row)
        assert (ticks >= cw).all() and (ticks <= ccw).all()
        assert (robot.joint_map.to_rad(ticks) >= np.asarray(morph.lower) - 1e-9).all()
        assert (robot.joint_map.to_rad(ticks) <= np.asarray(morph.upper) + 1e-9).all()


def test_a_whole_trial_never_trips_the_servos_angle_limit(rig) -> None:
    """The virtual servos log every goal they receive: all inside the EEPROM limits they were given."""
    from hilgait.trial.loop import run_trial
    from hilgait.trial.plan import TrialConfig

    genome = np.clip(default_genome(ACTIVE) + 0.4, 0, 1)
    rig.reset(joint_trajectory(genome, ACTIVE, np.zeros(1)).q[0])
    robot = DynamixelRobot(rig.port, ACTIVE, clock=rig.clock)
    with robot:
        run_trial(robot, rig.odometer(), genome, TrialConfig(periods=1, warmup_periods=0))
    cw, ccw = default_joint_map(ACTIVE).tick_limits
    goals = np.array(rig.truth().goal_ticks)
    assert (goals >= cw).all() and (goals <= ccw).all()


def test_telemetry_reads_a_servo_past_its_temperature_limit(rig) -> None:
    """Between trials a resting session must watch a hot servo cool; its overheating bit is the reading, not a fault."""
    rig.inject(heat=(1, 80.0))  # above the AX's 75 C limit: every reply carries the overheating bit
    try:
        robot = DynamixelRobot(rig.port, ACTIVE, clock=rig.clock)
        robot.bus.open()
        with pytest.raises(ServoFault, match="overheating"):  # an ordinary read reports the fault ...
            robot.bus.read_bytes(2, 36, 2)
        robot.bus.close()
        tel = robot.telemetry()  # ... telemetry reads the temperature through it
        assert tel.temperature_c[1] >= 75.0
    finally:
        rig.inject(heat=(1, 30.0))


@pytest.mark.parametrize("reads", [True, False], ids=["walking", "write-only (the move into the start pose)"])
def test_a_blocked_joint_ends_the_trial_within_2_s_torque_off(rig, reads) -> None:
    """A joint locked where it is (the rig's ``block``) while its goal moves away: a LoadStop naming it, and
    torque off on every servo within 2 s of the rig's clock; also when the caller only writes."""
    pose = joint_trajectory(default_genome(ACTIVE), ACTIVE, np.zeros(1)).q[0]
    rig.reset(pose)
    robot = DynamixelRobot(rig.port, ACTIVE, clock=rig.clock)
    with pytest.raises(LoadStop, match="servo 2 held its torque limit"):
        with robot:
            rig.inject(block=1)
            blocked_at = rig.truth().t
            for k in range(400):  # 4 s at 100 Hz, far longer than it may take
                target = pose.copy()
                target[1] += min(0.4, 0.01 * k)  # the knee's goal runs 0.4 rad away from where it is held
                robot.write(target)
                if reads:
                    robot.read()
                _wait(rig, 0.01)
    truth = rig.truth()
    assert not any(truth.torque)
    assert truth.t - blocked_at <= 2.0
    assert np.abs(np.array(truth.q) - pose)[1] < 0.02  # the block held


def test_a_servo_with_torque_off_only_cools(rig) -> None:
    """The thermal model heats a servo by the torque it makes; torque off makes none, whatever the twin last reported."""
    rig.reset(joint_trajectory(default_genome(ACTIVE), ACTIVE, np.zeros(1)).q[0])
    rig.inject(heat=(0, 30.0))
    robot = DynamixelRobot(rig.port, ACTIVE, clock=rig.clock)
    with robot:
        _wait(rig, 0.5)  # holding the pose against gravity: the servos make torque
    before = np.array(rig.truth().temperature)
    _wait(rig, 1.0)
    after = np.array(rig.truth().temperature)
    assert not any(rig.truth().torque)
    assert (after <= before + 1e-9).all(), f"torque off, yet {np.round(after - before, 4)} K"
