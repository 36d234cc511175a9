"""Fused hub distance and speed over time from a video or camera and/or the hub encoder (``hilgait track``)."""

from __future__ import annotations

import time

import numpy as np

from hilgait.calibration.file import load_calibration
from hilgait.clock import WallClock
from hilgait.errors import UserError
from hilgait.robot.camera import CameraFeed, MarkerTracker, VideoSource
from hilgait.robot.encoder import HubEncoder, StaleOdometry
from hilgait.robot.fusion import FusedOdometer, HubEstimate, HubFilter


def track(
    calibration: str, video: str | None = None, camera_index: int | None = None, encoder_port: str | None = None,
    out: str | None = None, plot: str | None = None, duration: float | None = None, rate: float = 10.0,
) -> int:
    """``hilgait track``: estimate the fused hub distance and speed at ``rate`` Hz, print them, optionally write a CSV and a plot."""
    if video is None and camera_index is None and encoder_port is None:
        raise UserError("track needs --video FILE, --camera N and/or --encoder PORT")
    if not rate > 0:
        raise UserError(f"--rate must be > 0 estimates per second, got {rate}")
    cal = load_calibration(calibration)
    radius = cal.hub.path_radius
    clock = WallClock()
    offline = video is not None and encoder_port is None  # a recording alone: as fast as it decodes
    feed: CameraFeed | None = None
    encoder: HubEncoder | None = None
    source_name: str | int | None = video if video is not None else camera_index
    if source_name is not None:
        camera = cal.require_camera()
        marker = cal.require_circle()
        t0 = 0.0 if offline else clock.now()
        source = VideoSource(source_name, t0=t0, latency=camera.latency, clock=clock)
        feed = CameraFeed(MarkerTracker(camera, marker), source, path_radius=radius, clock=clock)
    if encoder_port is not None:
        encoder = HubEncoder(encoder_port, cal.require_counts(), radius, clock=clock)
    rows = _recorded(feed, radius, rate) if offline and feed is not None else _live(encoder, feed, radius, clock, duration, rate)
    if not rows:
        raise UserError("no hub measurement at all: is the marker in view and the calibration for this camera?")
    t_first = rows[0][0]
    rows = [(t - t_first, a - rows[0][1], *rest) for t, a, *rest in rows]
    if offline:
        for r in rows[:: max(1, len(rows) // 20)]:
            print(f"t {r[0]:8.2f} s   distance {r[1]:8.3f} m   speed {r[2]:6.3f} m/s   +/- {r[3]:.4f} m")
    t, d = rows[-1][0], rows[-1][1]
    lost = f", {feed.lost} of {feed.frames} frames lost ({', '.join(f'{k}: {v}' for k, v in feed.lost_reasons.items())})" if feed else ""
    print(f"total: {d:.3f} m in {t:.2f} s{lost}")
    if out:
        with open(out, "w") as f:
            f.write("t_s,arc_m,speed_m_s,sigma_arc_m,sigma_speed_m_s\n")
            f.writelines(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows)
        print(f"trace -> {out}")
    if plot:
        _plot(rows, plot)
        print(f"plot -> {plot}")
    return 0


def _recorded(feed: CameraFeed, radius: float, rate: float) -> list[tuple[float, ...]]:
    """A recording alone, as fast as it decodes: the estimates on the frames' own time, one every ``1 / rate`` s."""
    last = {"t": 0.0}

    class FrameClock:
        def now(self) -> float:
            return last["t"]

        def sleep_until(self, t: float) -> None:
            last["t"] = max(last["t"], t)

    odo = FusedOdometer(camera=feed, hub_filter=HubFilter(radius), clock=FrameClock(), lag=0.0, stale_s=1e9)
    rows: list[tuple[float, ...]] = []
    next_t = 0.0
    while (tr := feed.step()) is not None:
        last["t"] = tr.t
        if tr.t >= next_t:
            try:
                rows.append(_row(odo.estimate()))
                next_t = tr.t + 1.0 / rate
            except StaleOdometry:
                pass
    return rows


def _live(
    encoder: HubEncoder | None, feed: CameraFeed | None, radius: float, clock: WallClock, duration: float | None, rate: float,
) -> list[tuple[float, ...]]:
    """The sensors in wall time: an estimate printed every ``1 / rate`` s until ``duration``, the video's end or Ctrl-C;
    the sensors closed on the way out."""
    odo = FusedOdometer(encoder=encoder, camera=feed, hub_filter=HubFilter(radius), clock=clock)
    rows: list[tuple[float, ...]] = []
    if feed is not None:
        feed.start()
    start = clock.now()
    try:
        while duration is None or clock.now() - start < duration:
            time.sleep(1.0 / rate)
            try:
                row = _row(odo.estimate())
            except StaleOdometry as exc:
                print(f"waiting: {exc}")
                continue
            rows.append(row)
            print(f"t {row[0] - start:8.2f} s   distance {row[1]:8.3f} m   speed {row[2]:6.3f} m/s   +/- {row[3]:.4f} m")
            if feed is not None and feed.ended:
                break
    except KeyboardInterrupt:
        pass
    finally:
        if feed is not None:
            feed.stop()
        if encoder is not None:
            encoder.close()
    return rows


def _row(e: HubEstimate) -> tuple[float, float, float, float, float]:
    return (e.t, e.arc, e.speed, e.sigma_arc, e.sigma_speed)


def _plot(rows: list[tuple[float, ...]], path: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    a = np.array(rows)
    fig = Figure(figsize=(7, 5))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(a[:, 0], a[:, 1])
    ax1.fill_between(a[:, 0], a[:, 1] - 3 * a[:, 3], a[:, 1] + 3 * a[:, 3], alpha=0.3)
    ax1.set_ylabel("distance (m)")
    ax2.plot(a[:, 0], a[:, 2])
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path)
