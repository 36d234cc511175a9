"""The operator's live view fits an 80x24 terminal however many faults pile up: battery and keys stay on screen."""

from __future__ import annotations

import numpy as np
from rich.console import Console

from hilgait.morphology import morphology
from hilgait.trials.app.live import KEYS, render
from hilgait.trials.evaluation.view import SessionView


def test_the_panel_fits_80x24_with_long_faults_and_keeps_battery_and_keys():
    names = morphology("active").joint_names
    view = SessionView(title="hilgait: active, bo, pop 4 x 10, dry run", generations=10, joint_names=names, voltage=11.6,
                       temperature=np.linspace(40.0, 45.0, len(names)), remaining_trials=1, prior="weight 0.42, rho -0.31")
    for k in range(8):
        view.faults.append(f"generation 3 trial {k}/4: the bus is too slow for the safety checks: a read takes 13.6 ms, so each servo is read at 0 Hz")
    console = Console(width=80, height=24, record=True, color_system=None)
    console.print(render(view))
    lines = console.export_text().splitlines()
    assert len(lines) <= 24 and all(len(line) <= 80 for line in lines)
    text = "\n".join(lines)
    assert "battery        11.6 V" in text and "remaining   1 walk " in text
    assert "prior   weight 0.42, rho -0.31" in text  # a bo session's prior: its weight and rank correlation
    assert all(f"[{key}] {action}" in text for key, action in KEYS.items())  # the keys, in the panel's border
    assert "trial 7/4" in text and "trial 4/4" not in text  # the last faults, one line each
