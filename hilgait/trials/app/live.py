"""The operator's live view of an on-robot session (rich), and the keys that steer it.

Shows the generation and trial, the running trial's phase, live distance and
speed, every servo's temperature, the ETA, a bo session's twin prior (its
weight and rank correlation so far) and the last faults. Keys (when
stdin is a terminal): ``p`` pause, ``r`` resume, ``s`` skip the trial,
``a`` abort the session.

A fleet session's view has a row per rig under the panel (what it walks,
its hottest servo, its battery, its clock: each rig's heartbeat reply); a
key acts on every rig, a table row's number then a key on that rig only
(``2p``: pause rig 2).
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence

from rich.console import Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table

from hilgait.trials.evaluation.fleet import RigState
from hilgait.trials.evaluation.view import SessionView

KEYS = {"p": "pause", "r": "resume", "s": "skip", "a": "abort"}
FAULT_LINES = 3  # the last faults shown (the journal and report keep them all)
Send = Callable[[str, "int | None"], None]  # a fleet's key: its action for every rig (None) or the rig of that row (1-based)


def parse_key(typed: str) -> tuple[str, int | None] | None:
    """A fleet operator's keys as (action, rig): ``p`` pauses every rig (None), ``2p`` (or ``2 p``) rig 2 of the table only;
    None for anything else."""
    text = typed.replace(" ", "").lower()
    if not text or text[-1] not in KEYS:
        return None
    digits = text[:-1]
    if digits and not (digits.isdigit() and int(digits) >= 1):
        return None
    return KEYS[text[-1]], int(digits) if digits else None


def render(view: SessionView, rigs: Sequence[RigState] = ()) -> Panel:
    """The view as one rich panel that fits 80x24: battery in the head, the keys in the border, the last faults one line
    each; a fleet's rigs a row each (numbered as its keys count them)."""
    head = Table.grid(padding=(0, 2))
    head.add_row("generation", f"{view.generation + 1}/{view.generations}", "trial", f"{view.slot}", "status", view.status)
    head.add_row("phase", view.phase, "distance", f"{view.live_distance:6.2f} m", "speed", f"{view.live_speed:5.3f} m/s")
    eta = view.eta_s()
    head.add_row("best trial", _num(view.best_fitness, ".1f"), "fastest trial", _num(view.best_speed, ".3f", " m/s"), "ETA", "-" if eta != eta else _hms(eta))
    walks = f"{view.remaining_trials} walk{'' if view.remaining_trials == 1 else 's'}"
    head.add_row("remaining", walks, "battery", _num(view.voltage, ".1f", " V"), *(("prior", view.prior) if view.prior else ("", "")))
    parts: list[Table | str] = [head]
    if len(view.joint_names):
        temps = Table(title="servos", show_edge=False)
        for name in view.joint_names:
            temps.add_column(name, justify="right")
        if view.temperature is not None:
            temps.add_row(*[_num(t, ".0f", " C") for t in view.temperature])
        parts.append(temps)
    if rigs:
        table = Table(title="rigs", show_edge=False)
        for column in ("#", "rig", "walks", "hottest", "battery", "clock"):
            table.add_column(column, justify="right" if column in ("#", "hottest", "battery", "clock") else "left")
        for k, r in enumerate(rigs, 1):
            table.add_row(str(k), r.name, r.doing, _num(r.temperature_max, ".0f", " C"), _num(r.voltage, ".1f", " V"), _hms(r.clock))
        parts.append(table)
    faults = Table.grid()
    faults.add_column(no_wrap=True, overflow="ellipsis")  # one line each, however long the reason: the panel keeps its height
    for line in list(view.faults)[-FAULT_LINES:] or ["none"]:
        faults.add_row(line)
    keys = "keys: " + "  ".join(f"\\[{k}] {v}" for k, v in KEYS.items()) + ("  (all rigs; 2p: rig 2)" if rigs else "")  # \[ : a bracket
    return Panel(Group(*parts, "last faults:", faults), title=view.title, subtitle=keys)


def _num(x: float, spec: str, unit: str = "") -> str:
    """A number for the panel; a blank "-" where there is none yet (NaN: nothing measured)."""
    return "-" if x != x else f"{x:{spec}}{unit}"


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


@contextlib.contextmanager
def live_view(
    view: SessionView, commands: queue.Queue[str], enabled: bool = True, rigs: Callable[[], Sequence[RigState]] | None = None,
    send: Send | None = None,
) -> Iterator[None]:
    """Render ``view`` (and a fleet's ``rigs`` now) a few times a second and turn key presses into commands, while inside:
    into ``commands``, or a fleet's (action, rig) to ``send``."""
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
        put = send if send is not None else (lambda action, rig: commands.put(action))
        reader = threading.Thread(target=_read_keys, args=(put, stop, send is not None), daemon=True)
        reader.start()

    def now() -> Panel:
        return render(view, rigs() if rigs is not None else ())

    with Live(now(), refresh_per_second=4, transient=False) as live:

        def refresh() -> None:
            while not stop.is_set():
                live.update(now())
                time.sleep(0.25)

        painter = threading.Thread(target=refresh, daemon=True)
        painter.start()
        try:
            yield
        finally:
            stop.set()
            painter.join()
            live.update(now())
    if reader is not None:
        reader.join(timeout=0.5)


def _print_line(line: str) -> None:
    print(line, flush=True)


def _read_keys(put: Send, stop: threading.Event, numbered: bool) -> None:
    """Key presses from a terminal, without echo, until ``stop``: single keys, or (``numbered``, a fleet) a rig's number first."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        typed = ""
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready:
                key = os.read(fd, 1).decode(errors="ignore").lower()
                if numbered and (key.isdigit() or key == " "):
                    typed += key
                    continue
                parsed = parse_key(typed + key) if numbered else (KEYS[key], None) if key in KEYS else None
                typed = ""
                if parsed is not None:
                    put(*parsed)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
