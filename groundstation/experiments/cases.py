"""What the two worked cases (``fig5``, ``fig7``) share: their scenario files, the
settle threshold, a grid of panels and the largest-distance panels (Figs. 6 and 8)."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from groundstation.analysis import plots
from groundstation.experiments.runs import CaseTask, CaseTrace

FIG5 = "fig5.toml"
FIG7 = "fig7.toml"
SETTLE_M = 0.1
"""``settle``: the time from which the gap stays within this (m)."""


def grid(rows: int, cols: int, width: float, height: float) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, height), dpi=plots.DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def case_cost(task: CaseTask) -> float:
    return 2.0 if task.sigma_db is None else 1.0


def max_distance_grid(
    traces: tuple[CaseTrace, ...], figure: str, what: str, converge: bool
) -> tuple[Figure, np.ndarray]:
    """One largest-distance panel per trace (Figs. 6 and 8), titled "FIGURE — strategy: WHAT"."""
    n = len(traces)
    fig, axes = grid(n, 1, 7.0, 3.6 * n)
    for ax, tr in zip(axes[:, 0], traces, strict=True):
        plots.plot_max_distance(
            ax,
            tr.times,
            tr.max_distance,
            tr.welzl[:, 2],
            max_range=(tr.times, tr.max_range),
            converge_time=tr.result.time_to_converge_s if converge else None,
            title=f"{figure} — {tr.strategy}: {what}",
        )
    return fig, axes
