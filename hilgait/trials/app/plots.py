"""Plots of sessions and studies as PNG (matplotlib's Agg canvas: no display, no global backend)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


def _figure(width: float = 7.0, height: float = 4.5):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def fitness_plot(generations: Sequence[Mapping[str, float]], path: str | Path, title: str = "") -> Path:
    """Mean +/- std fitness of each generation and its best (like the paper's Fig. 5)."""
    fig, ax = _figure()
    g = np.array([r["generation"] for r in generations], dtype=float) + 1
    mean = np.array([r["mean"] for r in generations], dtype=float)
    std = np.array([r["std"] for r in generations], dtype=float)
    ax.fill_between(g, mean - std, mean + std, alpha=0.3, label="mean +/- std")
    ax.plot(g, mean, label="mean")
    ax.plot(g, [r["best"] for r in generations], "--", label="best")
    ax.set(xlabel="generation", ylabel="fitness (Eq. 2)", title=title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path)
    return Path(path)


def study_plot(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str | Path, title: str = "") -> Path:
    """One mean +/- std curve per morphology over generations (the study's Fig. 5)."""
    fig, ax = _figure()
    for name, (mean, std) in curves.items():
        g = np.arange(1, len(mean) + 1)
        ax.fill_between(g, mean - std, mean + std, alpha=0.2)
        ax.plot(g, mean, label=name)
    ax.set(xlabel="generation", ylabel="fitness (Eq. 2)", title=title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path)
    return Path(path)


def sample_efficiency_plot(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]], path: str | Path, title: str = "",
    ylabel: str = "best fitness so far", target: float | None = None, xlabel: str = "evaluations",
) -> Path:
    """A score against evaluations (log x): label -> (evaluations, mean, std over seeds); ``target``: a dashed line."""
    fig, ax = _figure()
    for name, (n, mean, std) in curves.items():
        ax.fill_between(n, mean - std, mean + std, alpha=0.2)
        ax.plot(n, mean, label=name)
    if target is not None:
        ax.axhline(target, color="black", linestyle="--", linewidth=0.8, label="target")
    ax.set_xscale("log")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(path)
    return Path(path)
