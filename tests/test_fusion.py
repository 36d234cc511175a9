"""The hub Kalman filter on seeded simulated tracks: unbiased, 3-sigma bands cover the truth, gating works."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilgait.robot.encoder import EncoderSample, StaleOdometry
from hilgait.robot.fusion import CAMERA, ENCODER, FusedOdometer, HubFilter, Measurement, wrap

CPL = 2400.0
Q_ENC = 2 * math.pi / CPL
SIGMA_ENC = Q_ENC / math.sqrt(12)
SIGMA_CAM = 0.002  # rad, ~1 mm at 0.55 m


def track(seed: int, duration: float = 14.0):
    """A gait-like hub angle: a mean rate with a 2 Hz step wobble and a slow drift of speed."""
    rng = np.random.default_rng(seed)
    w0, a, ph, drift = rng.uniform(0.1, 1.0), rng.uniform(0.0, 0.05), rng.uniform(0, 2 * np.pi), rng.uniform(-0.02, 0.02)
    return lambda t: w0 * t + drift * t**2 + a * np.sin(2 * np.pi * 2.0 * t + ph) - a * np.sin(ph)


def measurements(yaw, seed: int, duration: float = 14.0, encoder: bool = True, camera: bool = True, outliers: float = 0.0) -> list[Measurement]:
    rng = np.random.default_rng(seed + 1000)
    out = []
    if encoder:
        for t in np.arange(0.0, duration, 1 / 250):
            out.append(Measurement(t, Q_ENC * np.round(yaw(t) / Q_ENC), SIGMA_ENC, ENCODER))
    if camera:
        for t in np.arange(0.0, duration, 1 / 30) + 0.005:
            if rng.random() < 0.05:
                continue  # dropped frame
            z = yaw(t) + rng.normal(0.0, SIGMA_CAM) + 1.3  # the camera's zero is elsewhere
            if rng.random() < outliers:
                z += rng.choice([-1, 1]) * rng.uniform(0.05, 1.0)
            out.append(Measurement(t, wrap(z), SIGMA_CAM, CAMERA))
    return sorted(out, key=lambda m: m.t)


def run(yaw, ms, eval_times):
    f = HubFilter()
    it = iter(ms)
    m = next(it)
    res = []
    for te in eval_times:
        while m is not None and m.t <= te:
            f.update(m)
            m = next(it, None)
        e = f.estimate(te)
        res.append((e.angle, e.sigma_arc / f.path_radius, yaw(te)))
    return f, np.array(res)


@pytest.mark.parametrize("encoder,camera", [(True, True), (True, False), (False, True)])
def test_filter_is_unbiased_and_its_3_sigma_band_covers_the_truth(encoder: bool, camera: bool) -> None:
    normalized = []
    cover = []
    for seed in range(12):
        yaw = track(seed)
        times = np.arange(0.5, 14.0, 0.1)
        _, r = run(yaw, measurements(yaw, seed, encoder=encoder, camera=camera), times)
        est, sig, truth = r.T
        # Distance from the first evaluation: offsets of the frame cancel.
        err = (est - est[0]) - (truth - truth[0])
        band = np.sqrt(sig**2 + sig[0] ** 2)
        normalized.append(err[-1] / band[-1])
        cover.append(np.abs(err[1:]) <= 3 * band[1:])
    normalized = np.array(normalized)
    assert abs(normalized.mean()) < 3 / math.sqrt(len(normalized))  # unbiased at 3 sigma of the mean
    assert np.concatenate(cover).mean() >= 0.99
    assert normalized.std() < 1.5  # the stated sigma is not optimistic


def test_gating_rejects_injected_outliers() -> None:
    yaw = track(5)
    ms = measurements(yaw, 5, encoder=False, camera=True, outliers=0.05)
    f, r = run(yaw, ms, np.arange(0.5, 14.0, 0.1))
    est, sig, truth = r.T
    err = (est - est[0]) - (truth - truth[0])
    injected = sum(abs(wrap(m.angle - 1.3 - yaw(m.t))) > 0.02 for m in ms)
    assert injected >= 10 and injected <= f.stats.rejected[CAMERA] <= injected + 2
    assert f.stats.reanchored[CAMERA] == 0
    assert np.abs(err).max() < 4 * np.sqrt(sig**2 + sig[0] ** 2).max()
    # Without the gate the same outliers pull the estimate far off.
    g = HubFilter(gate=1e9)
    g_est = []
    for m in ms:
        g.update(m)
        g_est.append(g.estimate().angle - yaw(m.t))
    g_err = np.array(g_est) - g_est[0]
    assert np.sqrt(np.mean(g_err**2)) > 3 * np.sqrt(np.mean(err**2))


def test_fused_rate_and_offset_are_learned_and_encoder_reset_does_not_jump() -> None:
    yaw = track(2)
    ms = measurements(yaw, 2)
    # The board resets at 7 s: epoch 1 starts again from count 0.
    reset = [Measurement(m.t, m.angle - (Q_ENC * round(yaw(7.0) / Q_ENC)), m.sigma, m.sensor, 1) if m.sensor == ENCODER and m.t >= 7.0 else m for m in ms]
    f, r = run(yaw, reset, np.arange(0.5, 14.0, 0.1))
    est, sig, truth = r.T
    err = (est - est[0]) - (truth - truth[0])
    assert np.abs(err).max() < 0.003
    e = f.estimate(14.0)
    true_rate = (yaw(14.0 + 1e-4) - yaw(14.0 - 1e-4)) / 2e-4
    assert abs(e.rate - true_rate) < 4 * e.sigma_speed / f.path_radius + 0.01
    assert wrap(float(f.kf.x[2, 0]) - 1.3) == pytest.approx(0.0, abs=0.003)


class ListStream:
    """Measurements released by time, as a live sensor hands them over (late by ``latency``)."""

    def __init__(self, items, clock, latency: float = 0.0, sigma_angle: float = SIGMA_ENC) -> None:
        self.items, self.clock, self.latency, self.sigma_angle = list(items), clock, latency, sigma_angle

    def poll(self):
        now = self.clock.now()
        out = [m for m in self.items if m.t + self.latency <= now]
        self.items = self.items[len(out) :]
        return out


class Clock:
    t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = t


def test_fused_odometer_handles_late_camera_frames_and_goes_stale() -> None:
    yaw = track(7)
    ms = measurements(yaw, 7)
    clock = Clock()
    enc = ListStream([EncoderSample(m.t, m.angle, 0) for m in ms if m.sensor == ENCODER], clock, latency=0.002)
    cam = ListStream([m for m in ms if m.sensor == CAMERA], clock, latency=0.06)  # frames 60 ms late
    odo = FusedOdometer(encoder=enc, camera=cam, clock=clock, lag=0.1)
    with pytest.raises(StaleOdometry):
        odo.read()
    first = None
    for t in np.arange(0.1, 14.0, 0.01):
        clock.t = t
        r = odo.read()
        first = first or (r, yaw(t))
        assert abs((r.angle - first[0].angle) - (yaw(t) - first[1])) < 0.004
    assert odo.filter.stats.late == 0 and odo.filter.stats.rejected[CAMERA] <= 3
    assert r.arc == pytest.approx(0.55 * r.angle)
    clock.t = 15.0  # both sensors silent for a second
    with pytest.raises(StaleOdometry, match="no hub measurement"):
        odo.read()


def test_no_sensor_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="encoder, a camera"):
        FusedOdometer()


def test_the_kept_replay_gives_the_numbers_of_a_replay_from_scratch_at_every_read() -> None:
    """Encoder lines (one board reset, outliers), camera frames up to 50 ms late and out of order: the fused odometer, which
    keeps its replay between reads, against the plain algorithm (commit what is older than now - lag, replay the rest on a
    copy of the committed state) in the same run. Both do the same updates in the same order: equal to the last bit."""
    rng = np.random.default_rng(3)
    now = [0.0]
    clock = type("C", (), {"now": lambda self: now[0], "sleep_until": lambda self, t: None})()
    enc_q: list[EncoderSample] = []
    cam_q: list[Measurement] = []
    enc = type("E", (), {"sigma_angle": 0.001, "poll": lambda self: [enc_q.pop(0) for _ in range(len(enc_q))]})()
    cam = type("K", (), {"poll": lambda self: [cam_q.pop(0) for _ in range(len(cam_q))]})()
    odo = FusedOdometer(enc, cam, HubFilter(), clock=clock)
    ref, pending = HubFilter(), []
    t_enc, epoch = 0.0, 0
    for k in range(500):
        now[0] = k * 0.01
        new: list[Measurement] = []
        while t_enc <= now[0]:
            epoch += k == 250 and epoch == 0  # the board resets once
            s = EncoderSample(t_enc + rng.uniform(0, 0.002), 0.5 * t_enc + rng.normal(0, 0.001) + (0.3 if rng.random() < 0.01 else 0.0), epoch)
            enc_q.append(s)
            new.append(Measurement(s.t, s.angle, 0.001, ENCODER, s.epoch))
            t_enc += 0.004
        if k % 3 == 0 and rng.random() > 0.1:
            tc = now[0] - rng.uniform(0.0, 0.05)
            m = Measurement(tc, wrap(0.5 * tc + 0.2 + rng.normal(0, 0.003)), 0.003, CAMERA)
            cam_q.append(m)
            new.append(m)
        pending = sorted(pending + new, key=lambda m: m.t)
        while pending and pending[0].t <= now[0] - odo.lag:
            ref.update(pending.pop(0))
        snap = ref.snapshot()
        for m in pending:
            ref.update(m, record=False)
        expected = ref.estimate(now[0])
        ref.restore(snap)
        assert odo.estimate() == expected, k
    assert odo.filter.stats == ref.stats and ref.stats.rejected[ENCODER] > 5
