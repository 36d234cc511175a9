"""The operator's live view of an on-robot session (rich), and the keys that steer it.

Shows the generation and trial, the running trial's phase, live distance and
speed, every servo's temperature, the ETA, a bo session's twin prior (its
weight and rank correlation so far) and the last faults. Keys (when
stdin is a terminal): ``p`` pause, ``r`` resume, ``s`` skip the trial,
``a`` abort the session.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import sys
import threading
import time
from collections.abc import Iterator

from rich.console import Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table

from hilgait.trials.evaluation.view import SessionView

KEYS = {"p": "pause", "r": "resume", "s": "skip", "a": "abort"}
FAULT_LINES = 3  # the last faults shown (the journal and report keep them all)


def render(view: SessionView) -> Panel:
    """The view as one rich panel that fits 80x24: battery in the head, the keys in the border, the last faults one line each."""
    head = Table.grid(padding=(0, 2))
    head.add_row("generation", f"{view.generation + 1}/{view.generations}", "trial", f"{view.slot}", "status", view.status)
    head.add_row("phase", view.phase, "distance", f"{view.live_distance:6.2f} m", "speed", f"{view.live_speed:5.3f} m/s")
    eta = view.eta_s()
    head.add_row("best trial", _num(view.best_fitness, ".1f"), "fastest trial", _num(view.best_speed, ".3f", " m/s"), "ETA", "-" if eta != eta else _hms(eta))
    walks = f"{view.remaining_trials} walk{'' if view.remaining_trials == 1 else 's'}"
    head.add_row("remaining", walks, "battery", _num(view.voltage, ".1f", " V"), *(("prior", view.prior) if view.prior else ("", "")))
    temps = Table(title="servos", show_edge=False)
    for name in view.joint_names:
        temps.add_column(name, justify="right")
    if view.temperature is not None and len(view.joint_names):
        temps.add_row(*[_num(t, ".0f", " C") for t in view.temperature])
    faults = Table.grid()
    faults.add_column(no_wrap=True, overflow="ellipsis")  # one line each, however long the reason: the panel keeps its height
    for line in list(view.faults)[-FAULT_LINES:] or ["none"]:
        faults.add_row(line)
    keys = "keys: " + "  ".join(f"\\[{k}] {v}" for k, v in KEYS.items())  # \[ : a literal bracket, not rich markup
    return Panel(Group(head, temps, "last faults:", faults), title=view.title, subtitle=keys)


def _num(x: float, spec: str, unit: str = "") -> str:
    """A number for the panel; a blank "-" where there is none yet (NaN: nothing measured)."""
    return "-" if x != x else f"{x:{spec}}{unit}"


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@contextlib.contextmanager
def live_view(view: SessionView, commands: queue.Queue[str], enabled: bool = True) -> Iterator[None]:
    """Render ``view`` a few times a second and turn key presses into commands, while inside."""
    if not enabled:  # plain log lines instead: one per trial, rest and pause
        view.echo = _print_line
        try:
            yield
        finally:
            view.echo = None
        return
    stop = threading.Event()
    reader = None
    if sys.stdin.isatty():
        reader = threading.Thread(target=_read_keys, args=(commands, stop), daemon=True)
        reader.start()
    with Live(render(view), refresh_per_second=4, transient=False) as live:

        def refresh() -> None:
            while not stop.is_set():
                live.update(render(view))
                time.sleep(0.25)

        painter = threading.Thread(target=refresh, daemon=True)
        painter.start()
        try:
            yield
        finally:
            stop.set()
            painter.join()
            live.update(render(view))
    if reader is not None:
        reader.join(timeout=0.5)


def _print_line(line: str) -> None:
    print(line, flush=True)


def _read_keys(commands: queue.Queue[str], stop: threading.Event) -> None:
    """Single key presses from a terminal, without echo, until ``stop``."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                key = os.read(fd, 1).decode(errors="ignore").lower()
                if key in KEYS:
                    commands.put(KEYS[key])
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
