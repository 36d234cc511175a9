"""The operator's live view of an on-robot session (rich), and the keys that steer it.

Shows the generation and trial, the running trial's phase, live distance and
speed, every servo's temperature, the ETA and the last faults. Keys (when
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
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from rich.console import Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table

KEYS = {"p": "pause", "r": "resume", "s": "skip", "a": "abort"}


@dataclass
class SessionView:
    """Everything the live view shows; the session updates it, the view renders it."""

    title: str = ""
    generation: int = 0
    generations: int = 0
    trial: int = 0  # trials done so far in this session (all kinds)
    slot: str = ""  # e.g. "7/24", "elite", "reference"
    status: str = "starting"
    phase: str = ""
    live_distance: float = 0.0
    live_speed: float = 0.0
    best_fitness: float = float("nan")
    best_speed: float = float("nan")
    joint_names: tuple[str, ...] = ()
    temperature: np.ndarray | None = None
    voltage: float = float("nan")
    trial_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=20))
    remaining_trials: int = 0
    faults: deque[str] = field(default_factory=lambda: deque(maxlen=5))

    def eta_s(self) -> float:
        return float(np.mean(self.trial_seconds)) * self.remaining_trials if self.trial_seconds else float("nan")

    def render(self) -> Panel:
        head = Table.grid(padding=(0, 2))
        head.add_row("generation", f"{self.generation + 1}/{self.generations}", "trial", f"{self.slot}", "status", self.status)
        head.add_row("phase", self.phase, "distance", f"{self.live_distance:6.2f} m", "speed", f"{self.live_speed:5.3f} m/s")
        eta = self.eta_s()
        head.add_row("best fitness", f"{self.best_fitness:.1f}", "best speed", f"{self.best_speed:.3f} m/s", "ETA", "-" if eta != eta else _hms(eta))
        temps = Table(title="servos", show_edge=False)
        for name in self.joint_names:
            temps.add_column(name, justify="right")
        if self.temperature is not None and len(self.joint_names):
            temps.add_row(*[f"{t:.0f} C" for t in self.temperature])
        faults = "\n".join(self.faults) if self.faults else "none"
        keys = "keys: " + "  ".join(f"\\[{k}] {v}" for k, v in KEYS.items())  # \[ : a literal bracket, not rich markup
        return Panel(Group(head, temps, f"last faults:\n{faults}", f"battery {self.voltage:.1f} V", keys), title=self.title)


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@contextlib.contextmanager
def live_view(view: SessionView, commands: queue.Queue[str], enabled: bool = True) -> Iterator[None]:
    """Render ``view`` a few times a second and turn key presses into commands, while inside."""
    if not enabled:
        yield
        return
    stop = threading.Event()
    reader = None
    if sys.stdin.isatty():
        reader = threading.Thread(target=_read_keys, args=(commands, stop), daemon=True)
        reader.start()
    with Live(view.render(), refresh_per_second=4, transient=False) as live:

        def refresh() -> None:
            while not stop.is_set():
                live.update(view.render())
                time.sleep(0.25)

        painter = threading.Thread(target=refresh, daemon=True)
        painter.start()
        try:
            yield
        finally:
            stop.set()
            painter.join()
            live.update(view.render())
    if reader is not None:
        reader.join(timeout=0.5)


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
