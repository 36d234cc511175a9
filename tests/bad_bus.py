"""Virtual AX-18As on a pty whose replies are spoiled on purpose, served from their own process (the pty path of the bad-reply tests).

``bad_bus(rules)`` starts the process and yields a ``BadBus``: ``port`` (the pty the driver opens), ``add(rule)``
and ``clear()`` to change the ``BadReply`` rules while it runs, ``spoiled()`` (replies spoiled so far) and
``torque()`` (each servo's torque enable). With ``encoder_counts`` it also serves a virtual hub encoder that
stands still (``encoder_port``), so a whole CLI session can be pointed at it. No physics: present values are
``present`` (ticks) and stay there.
"""

from __future__ import annotations

import multiprocessing
import os
import select
import signal
import time
import tty
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict
from typing import Any

import numpy as np

from hilgait.sim_twin.bad_replies import BadReply
from hilgait.sim_twin.virtual_bus import VirtualBus
from hilgait.sim_twin.virtual_encoder import VirtualEncoder


def _serve(conn: Any, ids: tuple[int, ...], rules: list[dict], present: list[int], encoder_counts: float | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    bus = VirtualBus(ids)
    n = len(ids)
    bus.set_present(np.array(present), np.zeros(n), np.zeros(n), np.full(n, 30.0))
    for rule in rules:
        bus.spoiler.add(BadReply(**rule))
    encoder = VirtualEncoder(encoder_counts) if encoder_counts else None
    conn.send((os.ttyname(slave), encoder.port if encoder is not None else None))
    try:
        while True:
            readable, _, _ = select.select([master, conn], [], [], 0.004)
            now = time.monotonic()
            if encoder is not None:
                encoder.on_tick(now, 0.0)
            if master in readable:
                try:
                    data = os.read(master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                for _, raw in bus.receive(data, now) if data else []:
                    if raw:
                        try:
                            os.write(master, raw)  # the whole spoiled reply at once: a stale reply and the real one arrive together
                        except OSError:
                            pass
            if conn in readable:
                try:
                    kind, *args = conn.recv()
                except (EOFError, OSError):
                    break
                if kind == "stop":
                    conn.send(None)
                    break
                if kind == "add":
                    bus.spoiler.add(BadReply(**args[0]))
                elif kind == "clear":
                    bus.spoiler.clear()
                conn.send((bus.spoiler.spoiled, bus.torque().tolist()))
    finally:
        if encoder is not None:
            encoder.close()
        os.close(master)
        os.close(slave)


class BadBus:
    def __init__(self, process: Any, conn: Any, port: str, encoder_port: str | None) -> None:
        self._process, self._conn = process, conn
        self.port, self.encoder_port = port, encoder_port

    def _ask(self, *message: Any) -> tuple[int, list[bool]]:
        self._conn.send(message)
        return self._conn.recv()

    def add(self, rule: BadReply) -> None:
        self._ask("add", asdict(rule))

    def clear(self) -> None:
        self._ask("clear")

    def spoiled(self) -> int:
        return self._ask("stats")[0]

    def torque(self) -> np.ndarray:
        return np.array(self._ask("stats")[1])

    def close(self) -> None:
        if self._process.is_alive():
            self._ask("stop")
        self._process.join(10)


@contextmanager
def bad_bus(
    rules: Sequence[BadReply] = (), ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6), present: Sequence[int] | None = None, encoder_counts: float | None = None,
) -> Iterator[BadBus]:
    ctx = multiprocessing.get_context("spawn")
    parent, child = ctx.Pipe()
    ticks = list(present) if present is not None else [500 + 7 * k for k in range(len(ids))]
    process = ctx.Process(target=_serve, args=(child, ids, [asdict(r) for r in rules], ticks, encoder_counts), daemon=True, name="bad-bus")
    process.start()
    child.close()
    if not parent.poll(60):
        process.terminate()
        raise RuntimeError("the bad bus did not start within 60 s")
    try:
        port, encoder_port = parent.recv()
    except EOFError:
        raise RuntimeError(f"the bad bus died on start (exit code {process.exitcode})") from None
    server = BadBus(process, parent, port, encoder_port)
    try:
        yield server
    finally:
        server.close()
