"""The comparison's plots: best speed so far (against trials and trial time) and the spread of the best gaits' walks."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hilgait.trials.app.compare.comparison import Comparison
from hilgait.trials.app.compare.stats import mean_std


def _figure(width: float = 7.0, height: float = 4.5, cols: int = 1) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(1, cols, squeeze=False)[0]


def write_plots(c: Comparison, out: Path) -> dict[str, Path]:
    """best_so_far.png (best speed so far against trials and trial time, one line per session) and rewalk_spread.png."""
    fig, (a, b) = _figure(12.0, 4.5, 2)
    for i, g in enumerate(c.groups):
        for k, s in enumerate(g.sessions):
            label = g.name if k == 0 else None
            a.step(s.curve_trials, s.curve_speed, where="post", color=f"C{i}", alpha=0.8, label=label)
            b.step(s.curve_time_s / 60.0, s.curve_speed, where="post", color=f"C{i}", alpha=0.8, label=label)
    a.set(xlabel="trials (attempts)", ylabel="best speed so far (m/s)", title="best speed so far")
    b.set(xlabel="trial time (min; simulated for the twin)", ylabel="best speed so far (m/s)", title="against time spent")
    for ax in (a, b):
        ax.legend()
        ax.grid(alpha=0.3)
    fig.tight_layout()
    curve = out / "best_so_far.png"
    fig.savefig(curve)

    fig, (ax,) = _figure()
    for i, g in enumerate(c.groups):
        n = len(g.sessions)
        for k, s in enumerate(g.sessions):
            x0 = i + (k - (n - 1) / 2) * (0.6 / max(n, 1))
            jitter = np.linspace(-0.03, 0.03, len(s.best.speed)) if len(s.best.speed) > 1 else np.zeros(1)
            ax.plot(x0 + jitter, s.best.speed, ".", color=f"C{i}", alpha=0.6)
            ax.plot([x0], [np.mean(s.best.speed)], "_", color=f"C{i}", ms=14, mew=2)
        x = g.sample(c.unit)
        m, sd = mean_std(x)
        ax.errorbar([i + 0.38], [m], yerr=[0.0 if math.isnan(sd) else sd], fmt="o", color="k", capsize=4)
    ax.set_xticks(range(len(c.groups)), [g.name for g in c.groups])
    ax.set(ylabel="speed (m/s)", title=f"walks of the best gaits (dots), session means (bars), group mean +/- std over {c.unit} (black)")
    ax.title.set_fontsize(9)
    ax.grid(alpha=0.3)
    spread = out / "rewalk_spread.png"
    fig.savefig(spread)
    return {"best_so_far.png": curve, "rewalk_spread.png": spread}
