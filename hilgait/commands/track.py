"""``hilgait track``: fused hub distance and speed over time, from a video or camera and/or the encoder."""

from __future__ import annotations

import argparse
import time

from hilgait.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="print and save the fused hub distance and speed over time")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--video", help="a video file of the rig")
    src.add_argument("--camera", type=int, help="a camera device index")
    p.add_argument("--encoder", help="serial port of the hub encoder")
    p.add_argument("--calibration", required=True, help="calibration file (see `hilgait calibrate`)")
    p.add_argument("--out", help="write a CSV trace here (t, arc, speed, sigma_arc, sigma_speed)")
    p.add_argument("--plot", help="save a plot of distance and speed to this image file")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (live sources)")
    p.add_argument("--rate", type=float, default=10.0, help="estimates per second (default 10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hilgait.calibration.file import load_calibration
    from hilgait.clock import WallClock
    from hilgait.robot.camera import CameraFeed, MarkerTracker, VideoSource
    from hilgait.robot.encoder import HubEncoder, StaleOdometry
    from hilgait.robot.fusion import FusedOdometer, HubFilter

    if args.video is None and args.camera is None and args.encoder is None:
        raise UserError("track needs --video FILE, --camera N and/or --encoder PORT")
    if not args.rate > 0:
        raise UserError(f"--rate must be > 0 estimates per second, got {args.rate}")
    cal = load_calibration(args.calibration)
    radius = cal.hub.path_radius
    clock = WallClock()
    offline = args.video is not None and args.encoder is None  # a recording alone: as fast as it decodes
    feed = encoder = None
    if args.video is not None or args.camera is not None:
        camera = cal.require_camera()
        marker = cal.require_circle()
        t0 = 0.0 if offline else clock.now()
        source = VideoSource(args.video if args.video is not None else args.camera, t0=t0, latency=camera.latency, clock=clock)
        feed = CameraFeed(MarkerTracker(camera, marker), source, path_radius=radius, clock=clock)
    if args.encoder is not None:
        encoder = HubEncoder(args.encoder, cal.require_counts(), radius, clock=clock)
    rows = []
    if offline:
        last = {"t": 0.0}

        class FrameClock:
            def now(self) -> float:
                return last["t"]

            def sleep_until(self, t: float) -> None:
                last["t"] = max(last["t"], t)

        odo = FusedOdometer(camera=feed, hub_filter=HubFilter(radius), clock=FrameClock(), lag=0.0, stale_s=1e9)
        next_t = 0.0
        while (tr := feed.step()) is not None:
            last["t"] = tr.t
            if tr.t >= next_t:
                try:
                    rows.append(_row(odo.estimate()))
                    next_t = tr.t + 1.0 / args.rate
                except StaleOdometry:
                    pass
    else:
        odo = FusedOdometer(encoder=encoder, camera=feed, hub_filter=HubFilter(radius), clock=clock)
        if feed is not None:
            feed.start()
        start = clock.now()
        try:
            while args.duration is None or clock.now() - start < args.duration:
                time.sleep(1.0 / args.rate)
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
    if args.out:
        with open(args.out, "w") as f:
            f.write("t_s,arc_m,speed_m_s,sigma_arc_m,sigma_speed_m_s\n")
            f.writelines(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows)
        print(f"trace -> {args.out}")
    if args.plot:
        _plot(rows, args.plot)
        print(f"plot -> {args.plot}")
    return 0


def _row(e) -> tuple[float, float, float, float, float]:
    return (e.t, e.arc, e.speed, e.sigma_arc, e.sigma_speed)


def _plot(rows: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    a = np.array(rows)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    ax1.plot(a[:, 0], a[:, 1])
    ax1.fill_between(a[:, 0], a[:, 1] - 3 * a[:, 3], a[:, 1] + 3 * a[:, 3], alpha=0.3)
    ax1.set_ylabel("distance (m)")
    ax2.plot(a[:, 0], a[:, 2])
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
