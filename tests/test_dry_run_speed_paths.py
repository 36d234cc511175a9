"""The dry run's fast paths give what the plain ones give: the tracker's window search, the 1x1 inverse of the filter,
the virtual rig's present registers in scalar arithmetic, a SimRig that hands OpenCV's threads back, and a capped twin's
array motor calls, the dry run's speed prediction reused for a genome walked again, the thermal model and the stall watch in scalar arithmetic, a virtual servo's goal-only write, a
whole packet's parse and a tick's one telemetry copy."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from hilgait.calibration.file import CameraCal, MarkerCal
from hilgait.calibration.hub import fit_circle, marker_observations
from hilgait.gait.controller import joint_trajectory
from hilgait.gait.genome import default_genome, genes
from hilgait.morphology import AX18_STALL_TORQUE_NM, morphology
from hilgait.robot import ax18
from hilgait.robot.aruco import aruco_detector, detect_marker
from hilgait.robot.camera import Frame, MarkerTracker
from hilgait.robot.dynamixel import DynamixelRobot
from hilgait.robot.fusion import CAMERA, ENCODER, HubFilter, Measurement
from hilgait.robot.interface import JointState
from hilgait.robot.protocol1 import PacketParser, encode
from hilgait.robot.safety import SafetyPolicy, StallWatch, Telemetry, blocked_joints
from hilgait.sim_twin.inprocess_rig import SimRig
from hilgait.sim_twin.physics import TwinPhysics, Variation
from hilgait.sim_twin.synthetic_camera import Pinhole, SyntheticCamera, lap_track, track_truth
from hilgait.sim_twin.twin import TwinRobot
from hilgait.sim_twin.virtual_bus import AMBIENT_C, THERMAL_RISE_AT_STALL_K, THERMAL_TIME_CONSTANT_S, VirtualServo, thermal_step
from hilgait.trial.plan import TrialConfig
from hilgait.trials.evaluation.predict import SpeedPredictor, repeatable, walk_speed

PIN = Pinhole()
CAM = CameraCal(640, 480, tuple(tuple(r) for r in PIN.K.tolist()), (0.0,) * 5, 0.0)


@pytest.fixture(scope="module")
def circle() -> MarkerCal:
    t, yaw, pitch = lap_track(1.1, seed=1)
    cam = SyntheticCamera(track_truth(t, yaw, pitch), drop=0.0, seed=1)
    return fit_circle(*marker_observations([f.image for f in iter(cam.read, None)], CAM, MarkerCal()))


def test_the_window_detector_finds_the_corners_the_whole_frame_gives() -> None:
    cam = SyntheticCamera(lambda: None, drop=0.0, seed=2)
    whole, window = aruco_detector("DICT_4X4_50"), aruco_detector("DICT_4X4_50", min_perimeter_rate=1.0 / 3.0)
    for yaw in np.linspace(0.0, 2 * math.pi, 40, endpoint=False):
        image = cam.render(float(yaw), 0.01)
        full = detect_marker(whole, image, 0)
        assert full is not None
        lo, hi = full.min(axis=0), full.max(axis=0)
        half = (hi - lo).max() * 3.0 / 2 + 8  # the tracker's window (roi_scale 3)
        x0, y0 = (int(max(v, 0)) for v in (lo + hi) / 2 - half)
        x1, y1 = (int(v) for v in (lo + hi) / 2 + half)
        found = detect_marker(window, image[y0:y1, x0:x1], 0)
        assert found is not None
        # sub-pixel refinement from the same candidate in a cropped image: the same corners to well under a pixel
        assert np.abs(found + (x0, y0) - full).max() < 0.05


def test_a_frame_lost_in_transport_leaves_the_next_frame_tracked_as_if_it_had_not_been(circle: MarkerCal) -> None:
    t, yaw, pitch = lap_track(0.2, seed=3)
    frames = list(iter(SyntheticCamera(track_truth(t, yaw, pitch), drop=0.0, seed=3).read, None))
    steady, dropped = MarkerTracker(CAM, circle), MarkerTracker(CAM, circle)
    for k, frame in enumerate(frames[:20]):
        a = steady.track(frame)
        if k % 4 == 2:
            lost = dropped.track(Frame(frame.t, None))
            assert lost.lost and lost.reason == "no frame"
            continue
        b = dropped.track(frame)
        assert not a.lost and not b.lost
        assert b.angle == pytest.approx(a.angle, abs=1e-4)  # rad; both found the marker in a window around the last corners


def _stream(n: int, seed: int) -> list[Measurement]:
    rng = np.random.default_rng(seed)
    out, theta = [], 0.0
    for k in range(n):
        theta += 0.002
        out.append(Measurement(0.004 * k, theta + rng.normal(0.0, 1e-3) + (0.4 if k > n // 2 else 0.0), 2e-3, ENCODER, int(k > n // 2)))
        if k % 8 == 3:
            a = theta + 0.1 + rng.normal(0.0, 2e-3) + (1.0 if n // 4 < k < n // 4 + 150 else 0.0)  # a jump: rejected, then re-anchored
            out.append(Measurement(0.004 * k + 0.001, (a + math.pi) % (2 * math.pi) - math.pi, 3e-3, CAMERA))
    return out


def test_the_filters_one_by_one_inverse_gives_numpys_inverse_to_the_bit() -> None:
    fast, plain = HubFilter(), HubFilter()
    plain.kf.inv = np.linalg.inv  # filterpy's default
    for m in _stream(3000, 5):
        assert fast.update(m) == plain.update(m)
    assert np.array_equal(fast.kf.x, plain.kf.x) and np.array_equal(fast.kf.P, plain.kf.P)
    assert fast.stats == plain.stats and fast.stats.reanchored[CAMERA] >= 1 and len(fast.anchors) == 2


def test_the_present_registers_are_the_joint_maps_and_the_unit_conversions() -> None:
    with SimRig("active") as rig:
        core = rig.core
        jmap, n = core.jmap, len(core.jmap.joints)
        rng = np.random.default_rng(7)
        for _ in range(300):
            state = JointState(
                t=0.0, position=rng.uniform(-3.0, 3.0, n), velocity=rng.normal(0.0, 8.0, n) * rng.integers(0, 2, n), effort=rng.normal(0.0, 1.5, n),
            )
            state.velocity[0] = -1e-3  # rounds to 0 with the direction bit set, as the array conversion does
            ticks, speed, load = core._present_registers(state)
            sign = jmap.servo_sign()
            assert ticks == jmap.to_ticks(state.position, clamp=False).tolist()
            assert speed == ax18.rad_s_to_speed_raw(sign * state.velocity).tolist()
            assert load == ax18.nm_to_load_raw(sign * state.effort).tolist()


def test_an_inprocess_rig_runs_opencv_in_its_thread_and_gives_the_threads_back() -> None:
    before = cv2.getNumThreads()
    with SimRig("active"):
        assert cv2.getNumThreads() == 1  # setNumThreads(0): no pool, the caller's thread
    assert cv2.getNumThreads() == before


def _capped_walk(per_joint_every_tick: bool) -> np.ndarray:
    """A capped twin walked through ``write`` (the array call once PyBullet holds the caps) or with a call per joint at
    every tick (the old path); caps change mid-walk and a servo goes limp and comes back."""
    m = morphology("active")
    traj = joint_trajectory(default_genome(m), m, np.arange(300) / 100.0).q
    twin = TwinRobot(m)
    try:
        twin.reset(traj[0])
        twin.command(traj[0], enabled=True, torque_limit=1.5, speed_limit=5.0)
        out = []
        for k, q in enumerate(traj):
            if k == 100:
                twin.command(q, speed_limit=np.array([3.0, 6.0, 4.0, 3.0, 6.0, 4.0]))
            elif k == 200:
                twin.command(q, enabled=np.array([True, False, True, True, True, True]))
            elif k == 230:
                twin.command(q, enabled=True, speed_limit=math.inf)
            elif per_joint_every_tick:
                twin._goal = twin._checked_goal(q)
                twin._apply_per_joint()
            else:
                twin.write(q)
                assert twin._plan, "a goal-only write with the caps held goes out as the array call"
            twin.step_until((k + 1) / 100.0)
            s = twin.joint_state()
            out.append(np.concatenate([s.position, s.velocity, twin.hub_angles()]))
        return np.array(out)
    finally:
        twin.close()


def test_a_capped_twins_array_calls_keep_the_caps_a_call_per_joint_sent() -> None:
    fast, per_joint = _capped_walk(False), _capped_walk(True)
    assert np.array_equal(fast, per_joint)  # the same process, the same machine: bit for bit
    m = morphology("active")
    uncapped = TwinRobot(m)
    try:
        traj = joint_trajectory(default_genome(m), m, np.arange(100) / 100.0).q
        uncapped.reset(traj[0])
        uncapped.command(traj[0], enabled=True, torque_limit=1.5)
        for k, q in enumerate(traj):
            uncapped.write(q)
            uncapped.step_until((k + 1) / 100.0)
        assert np.abs(uncapped.joint_state().position - fast[99, :6]).max() > 0.01  # the caps matter in this walk
    finally:
        uncapped.close()


def test_a_genome_walked_again_gets_the_prediction_a_new_walk_gives_and_a_varying_twin_walks_it_again() -> None:
    cfg = TrialConfig(periods=1, warmup_periods=1)
    m = morphology("active")
    rng = np.random.default_rng(5)
    a, b = rng.uniform(0.0, 1.0, (2, len(genes(m))))
    predictor = SpeedPredictor("active", cfg, inline=True)
    try:
        first, _, again = (predictor.extra(predictor.submit(g))["predicted_speed"] for g in (a, b, a))
        assert again == first
        fresh = TwinRobot(m)
        try:  # a new twin that walked b first, then a: what a walk of a gives whatever was walked before it
            walk_speed(fresh, cfg, b)
            assert walk_speed(fresh, cfg, a) == first  # one process, one machine: bit for bit
        finally:
            fresh.close()
    finally:
        predictor.close()
    varying = TwinPhysics(variation=Variation(ground_friction=0.3, seed=2))
    assert not repeatable(varying) and repeatable(TwinPhysics())
    predictor = SpeedPredictor("active", cfg, varying, inline=True)
    try:
        speeds = [predictor.extra(predictor.submit(a))["predicted_speed"] for _ in range(2)]
        assert speeds[0] != speeds[1]  # each trial draws its own friction: walked again, not reused
    finally:
        predictor.close()


def test_the_thermal_step_in_scalar_arithmetic_is_the_array_equation() -> None:
    def array_form(temp_c: np.ndarray, torque_nm: np.ndarray, dt: float, enabled: np.ndarray | None) -> np.ndarray:
        tau = torque_nm if enabled is None else np.where(enabled, torque_nm, 0.0)
        target = AMBIENT_C + THERMAL_RISE_AT_STALL_K * (tau / AX18_STALL_TORQUE_NM) ** 2
        return temp_c + (target - temp_c) * (1.0 - np.exp(-dt / THERMAL_TIME_CONSTANT_S))

    rng = np.random.default_rng(8)
    for k in range(3000):
        temp, tau = rng.uniform(20.0, 80.0, 6), rng.normal(0.0, 1.5, 6)
        dt = (1.0 / 240.0, 1001 / 240 - 1000 / 240, float(rng.uniform(0.0, 5.0)))[k % 3]
        enabled = rng.integers(0, 2, 6).astype(bool) if k % 2 else None
        assert np.array_equal(thermal_step(temp, tau, dt, enabled), array_form(temp, tau, dt, enabled))


def _blocked_joints_array_form(watch: StallWatch, tel: Telemetry, policy: SafetyPolicy, torque_limit_nm: float) -> tuple[StallWatch, np.ndarray]:
    """The stall watch's rule in numpy arrays, as it was written before the scalar form."""
    t = np.asarray(tel.sampled_t, dtype=float)
    fresh = np.isfinite(t) & ~(t <= watch.seen)
    p, error = np.asarray(tel.position_rad, dtype=float), np.abs(np.asarray(tel.goal_rad, dtype=float) - tel.position_rad)
    straining = (np.abs(tel.load_nm) >= policy.stall_fraction * torque_limit_nm) & (error >= policy.stall_error_rad)
    going = ~np.isnan(watch.since) & (t - watch.seen <= policy.stall_gap_s)
    progress = (np.abs(p - watch.position) > policy.stall_move_rad) | (error < watch.error - policy.stall_move_rad)
    carry = fresh & straining & going & ~progress
    begin = fresh & straining & ~carry
    end = fresh & ~straining

    def pick(old: np.ndarray, new: np.ndarray) -> np.ndarray:
        return np.where(begin, new, np.where(end, np.nan, old))

    watch = StallWatch(seen=np.where(fresh, t, watch.seen), since=pick(watch.since, t), position=pick(watch.position, p), error=pick(watch.error, error))
    return watch, fresh & straining & (t - watch.since >= policy.stall_s)


def test_the_stall_watch_in_scalar_arithmetic_is_the_array_rule() -> None:
    policy, n, rng = SafetyPolicy(), 6, np.random.default_rng(9)
    scalar = array = StallWatch.idle(n)
    blocked = 0
    stuck_now = np.zeros(n, dtype=bool)
    for k in range(4000):  # servos read now and then (stale or NaN readings too), each stuck or free for stretches of ~2 s
        if k % 200 == 0:
            stuck_now = rng.random(n) < 0.5
        sampled = np.where(rng.random(n) < 0.4, k * 0.01 - rng.integers(0, 2, n) * 0.02, np.nan)
        free = np.round(rng.normal(0.0, 0.05, n), 2)
        position = np.where(rng.random(n) < 0.02, np.nan, np.where(stuck_now, 0.1 + rng.choice([0.0, 0.01], n), free))
        load = np.where(stuck_now, rng.choice([1.75, -1.8], n), rng.choice([0.0, 1.0, 1.8], n))
        tel = Telemetry(k * 0.01, tuple(range(1, n + 1)), np.full(n, 40.0), np.full(n, 12.0), load,
                        sampled, position, position + np.where(stuck_now, 0.2, rng.choice([0.0, 0.03, 0.2], n)))
        scalar, stuck = blocked_joints(scalar, tel, policy, 1.8)
        array, stuck_array = _blocked_joints_array_form(array, tel, policy, 1.8)
        for a, b in ((scalar.seen, array.seen), (scalar.since, array.since), (scalar.position, array.position), (scalar.error, array.error)):
            assert np.array_equal(a, b, equal_nan=True)
        assert np.array_equal(stuck, stuck_array)
        blocked += int(stuck.sum())
    assert blocked > 0  # the stream blocks joints now and then: the rule's every branch is taken


def test_a_goal_only_write_does_what_the_general_write_does() -> None:
    rng = np.random.default_rng(10)
    for _ in range(3000):
        fast, general = VirtualServo(1), VirtualServo(1)
        cw, ccw = sorted(int(v) for v in rng.integers(0, 1024, 2)) if rng.random() < 0.7 else (0, 0)  # (0, 0): wheel mode, no limit
        for s in (fast, general):
            s.set("cw_angle_limit", cw)
            s.set("ccw_angle_limit", ccw)
        goal = int(rng.integers(0, 1100))
        data = goal.to_bytes(2, "little")
        # the general path: the same goal written with the register before it (its own value again)
        assert fast.write(30, data) == general.write(29, bytes([general.table[29]]) + data)
        assert fast.table == general.table


def test_a_packet_fed_whole_parses_as_it_does_byte_by_byte() -> None:
    rng = np.random.default_rng(11)
    for _ in range(3000):
        params = bytes(rng.integers(0, 256, int(rng.integers(0, 8)), dtype=np.uint8))
        raw = bytearray(encode(int(rng.integers(0, 254)), int(rng.integers(0, 256)), params))
        if rng.random() < 0.3:
            raw[int(rng.integers(2, len(raw)))] ^= 0x5A  # a corrupted byte: a bad checksum, a wrong length or ID, FF FF FF
        whole, split = PacketParser(), PacketParser()
        a = whole.feed(bytes(raw))
        b = [p for chunk in (raw[:1], raw[1:]) for p in split.feed(bytes(chunk))]  # the general loop (a byte waits in the buffer)
        assert a == b and whole.pending() == split.pending()


def test_a_ticks_telemetry_is_copied_once_and_reads_what_a_fresh_copy_gives() -> None:
    """The driver copies its health readings into a ``Telemetry`` once per health read (the tick's safety check); the
    runner's ``latest_telemetry`` later in the tick shares those arrays. Each snapshot equals a fresh copy, the plain path."""
    with SimRig("active") as rig, DynamixelRobot(rig.port, morphology("active"), read_speed_load=True, clock=rig.clock) as robot:
        shared = 0
        q = robot.read().position
        for k in range(120):
            robot.write(q + 0.2 * math.sin(k / 10.0))
            rig.clock.sleep_until(rig.clock.now() + 0.02)
            robot.read()
            rig.clock.sleep_until(rig.clock.now() + 0.005)
            for tel in (robot.latest_telemetry(), robot.latest_telemetry()):
                plain = Telemetry(
                    tel.t, robot._ids, robot._temp.copy(), robot._volt.copy(), robot._load.copy(), robot._sampled.copy(),
                    robot.joint_map.to_rad(robot._pos), robot._goal_at.copy(),
                )
                assert tel.t == rig.clock.now() and tel.ids == plain.ids
                for name in ("temperature_c", "voltage_v", "load_nm", "sampled_t", "position_rad", "goal_rad"):
                    assert np.array_equal(getattr(tel, name), getattr(plain, name), equal_nan=True), name
            snap = robot._snap
            shared += snap is not None and tel.load_nm is snap.load_nm
        assert tel.sampled_t is not None and np.isfinite(tel.sampled_t).all() and shared == 120  # every servo read; the fast path ran
