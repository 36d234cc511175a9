"""``hilgait demo``: the main job on its embedded default, the twin: a 1-2 minute GA session through the front door."""

from __future__ import annotations

import os
from pathlib import Path

from hilgait.trials.app.session import SessionSpec, launch
from hilgait.trials.session.settings import SessionSettings

DEMO = SessionSettings(morphology="active", optimizer="ga", pop=24, gens=8, mutation=0.5, seed=1)


def demo(out: Path | None, workers: int | None, twin: Path | None = None) -> int:
    """The paper's GA on the twin (on ``twin``'s physics if given), in ``out`` or ``logs/<time>-demo-...``; it ends with
    the summary every session ends with (its best, how to walk it, the files)."""
    spec = SessionSpec.twin({}, twin, out, workers, None, base=DEMO, kind="demo")
    s, n = spec.settings, workers or os.cpu_count() or 1
    print(
        f"hilgait demo: the paper's GA on the PyBullet twin, {s.morphology} morphology, pop {s.pop} x {s.gens} generations,"
        f" {n} worker{'s' if n != 1 else ''}"
    )
    return launch(spec)
