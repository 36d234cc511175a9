"""A virtual hub encoder on its own pty pair (or, ``pty=False``, an in-process ``LineLink``), speaking the line protocol of ``hilgait.robot.encoder``.

Attach it to the virtual rig (which calls ``on_tick(t, yaw, pitch)`` as the twin
steps, and ``close()``), or drive it yourself: ``play(yaw_of_t)``
runs it in real time from a synthetic track. Samples are emitted at
``rate_hz`` on the sample grid, the yaw linearly interpolated between ticks,
quantized to whole counts after optional Gaussian count noise. Faults:
``dropouts`` (silent windows ``(start, end)`` in seconds since the first tick, the board keeps counting),
``garbage_rate`` (per line, a burst of random bytes or a truncated line), and
``replug()`` (the USB cable pulled and put back, optionally resetting the
board). ``port`` is the slave path, or a stable symlink to it when ``link`` is
given (a replug then re-points the link, like a udev by-id name). In process
(``pty=False``) the lines go to ``cable``, which ``HubEncoder(opener=venc.opener)``
reads as its serial port: the same bytes, no OS serial, no thread.
"""

from __future__ import annotations

import math
import os
import threading
import time
import tty
from collections.abc import Callable, Sequence

import numpy as np

from hilgait.robot.encoder import format_line


class LineLink:
    """The in-process encoder cable: bytes the board wrote, read by ``HubEncoder`` as a serial port would be."""

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def in_waiting(self) -> int:
        return len(self._buf)

    def write(self, data: bytes) -> None:
        self._buf += data

    def read(self, size: int = 1) -> bytes:
        out = bytes(self._buf[:size])
        del self._buf[:size]
        return out

    def close(self) -> None:
        pass  # the cable stays; the board keeps writing


class VirtualEncoder:
    def __init__(
        self,
        counts_per_lap: float = 2400.0,
        rate_hz: float = 250.0,
        noise_counts: float = 0.0,
        dropouts: Sequence[tuple[float, float]] = (),
        garbage_rate: float = 0.0,
        start_count: int = 0,
        start_t_us: int = 0,
        link: str | os.PathLike | None = None,
        seed: int = 0,
        pty: bool = True,
    ) -> None:
        if not rate_hz > 0 or abs(counts_per_lap) < 1 or not 0 <= garbage_rate <= 1 or noise_counts < 0:
            raise ValueError("need rate_hz > 0, |counts_per_lap| >= 1, 0 <= garbage_rate <= 1, noise_counts >= 0")
        self.counts_per_lap = float(counts_per_lap)
        self.rate_hz = float(rate_hz)
        self.noise_counts = float(noise_counts)
        self.dropouts = tuple((float(a), float(b)) for a, b in dropouts)
        self.garbage_rate = float(garbage_rate)
        self._count0, self._t0_us = int(start_count), int(start_t_us)
        self._link = os.fspath(link) if link is not None else None
        self._rng = np.random.default_rng(seed)
        self._prev: tuple[float, float] | None = None  # (t, yaw) of the previous tick
        self._next_k = 0  # index of the next sample on the grid k / rate_hz
        self._start: float | None = None  # t of the first tick: dropouts count from here
        self._lock = threading.Lock()
        self.lines_sent = 0
        self.cable: LineLink | None = None if pty else LineLink()
        if pty:
            self._open_pty()
        else:
            self.port = "virtual-encoder (in process)"

    def opener(self, *args: object, **kwargs: object) -> LineLink:
        """``HubEncoder``'s ``opener`` for the in-process link (``pty=False``)."""
        if self.cable is None:
            raise RuntimeError("this virtual encoder is on a pty: open its port instead")
        return self.cable

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        slave_path = os.ttyname(self._slave)
        if self._link is None:
            self.port = slave_path
        else:
            tmp = f"{self._link}.tmp"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(slave_path, tmp)
            os.replace(tmp, self._link)
            self.port = self._link

    def _close_pty(self) -> None:
        if self.cable is not None:
            return
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def replug(self, reset: bool = False) -> None:
        """Pull the cable and plug it back: a new pty; with ``reset`` the board restarts (time and count from 0)."""
        with self._lock:
            self._close_pty()
            if reset and self._prev is not None:
                t, yaw = self._prev
                self._t0_us = -round(t * 1e6)
                self._count0 = -round(yaw / (2 * math.pi) * self.counts_per_lap)
            if self.cable is None:
                self._open_pty()

    def silence(self, t: float, seconds: float) -> None:
        """No lines for ``seconds`` from ``t`` (a dropout injected at run time; the board keeps counting)."""
        start = t if self._start is None else self._start
        with self._lock:
            self.dropouts = (*self.dropouts, (t - start, t - start + float(seconds)))

    def count_at(self, yaw: float) -> int:
        """The board's signed count at hub angle ``yaw`` (rad), without noise."""
        return self._count0 + round(yaw / (2 * math.pi) * self.counts_per_lap)

    def on_tick(self, t: float, yaw: float, pitch: float = 0.0) -> None:
        """The twin is at ``yaw`` (rad) at time ``t`` (s): emit every sample due up to ``t``."""
        with self._lock:
            prev = self._prev if self._prev is not None else (t, yaw)
            if self._prev is None:
                self._next_k = math.ceil(t * self.rate_hz - 1e-9)
                self._start = t
            start = t if self._start is None else self._start
            out = []
            while self._next_k / self.rate_hz <= t + 1e-12:
                ts = self._next_k / self.rate_hz
                self._next_k += 1
                if any(a <= ts - start < b for a, b in self.dropouts):
                    continue
                w = 0.0 if t == prev[0] else (ts - prev[0]) / (t - prev[0])
                y = prev[1] + w * (yaw - prev[1])
                noise = self._rng.normal(0.0, self.noise_counts) if self.noise_counts else 0.0
                count = self._count0 + round(y / (2 * math.pi) * self.counts_per_lap + noise)
                line = format_line(self._t0_us + round(ts * 1e6), count)
                if self.garbage_rate and self._rng.random() < self.garbage_rate:
                    if self._rng.random() < 0.5:
                        line = bytes(self._rng.integers(0, 256, int(self._rng.integers(1, 30)), dtype=np.uint8)) + line
                    else:
                        line = line[: int(self._rng.integers(1, len(line) - 1))] + b"\n"
                out.append(line)
            self._prev = (t, yaw)
            if out and self.cable is not None:
                self.cable.write(b"".join(out))
                self.lines_sent += len(out)
            elif out:
                try:
                    os.write(self._master, b"".join(out))
                    self.lines_sent += len(out)
                except (BlockingIOError, OSError):
                    pass  # nobody is reading: the bytes are lost, as on a USB CDC port

    def play(self, yaw_of_t: Callable[[float], float], duration: float, tick_hz: float = 240.0, stop: threading.Event | None = None) -> None:
        """Drive ``on_tick`` in real time from ``yaw_of_t(t)`` for ``duration`` s (t from 0); blocks."""
        start = time.monotonic()
        k = 0
        while (t := k / tick_hz) <= duration and not (stop is not None and stop.is_set()):
            delay = start + t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.on_tick(t, yaw_of_t(t), 0.0)
            k += 1

    def describe(self) -> dict:
        """What the virtual rig lists for this attachment (``RigHandle.attachments``)."""
        return {"kind": "hub_encoder", "port": self.port, "counts_per_lap": self.counts_per_lap, "rate_hz": self.rate_hz}

    def close(self) -> None:
        with self._lock:
            self._close_pty()
            if self._link is not None and os.path.islink(self._link):
                os.unlink(self._link)
