"""Plots of a mission, as functions over plain arrays (reused by ``simulate`` and the
experiments, not only by ``analyze``).

Each function takes a *target*: a matplotlib ``Axes`` to draw on (it returns it), or a
file path (it draws a new figure, writes a PNG there and returns the path). Figures are
made without pyplot (``Figure`` + the Agg canvas), so no GUI backend or global state is
touched and the functions are safe in any process.

- :func:`plot_trajectory`: the map, paper's Fig. 5 style: path flown, start and end,
  targets (initial and final), circles (optimal, footprint, …).
- :func:`plot_max_distance`: largest distance to a target against the optimal radius
  over time (Figs. 6 and 8), with the footprint radius and the drone's own max range.
- :func:`plot_ratio`, :func:`plot_altitude`, :func:`plot_rssi_ranges` (RSSI and range
  per beacon), :func:`plot_estimate_error`, :func:`plot_timeline` (modes, drops, stale
  ticks).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

Target = Axes | str | Path
Series = tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]
"""(times, values)."""
DPI = 110


@dataclass(frozen=True)
class CircleSpec:
    x: float
    y: float
    r: float
    label: str
    color: str = "tab:red"
    linestyle: str = "-"


def new_figure(width: float = 6.4, height: float = 4.8, rows: int = 1) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
    return fig, axes


def save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def _finish(ax: Axes, xlabel: str, ylabel: str, title: str) -> None:
    """What every single-axes plot ends with: labels, a light grid, the legend, the title."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title)


def _draw(target: Target, draw: Any, size: tuple[float, float] = (6.4, 4.8)) -> Any:
    if isinstance(target, Axes):
        draw(target)
        return target
    fig, (ax,) = new_figure(*size)
    draw(ax)
    return save(fig, target)


def plot_trajectory(
    target: Target,
    drone_xy: np.ndarray,
    targets_initial: np.ndarray,
    targets_final: np.ndarray | None = None,
    circles: Sequence[CircleSpec] = (),
    *,
    target_tracks: Sequence[np.ndarray] = (),
    labels: Sequence[str] | None = None,
    title: str | None = None,
    estimated: np.ndarray | None = None,
    zoom: tuple[float, float, float] | None = None,
) -> Any:
    """The map: path flown (``drone_xy`` (n, 2)), targets (m, 2), circles; ``estimated``:
    the drone's estimates of the targets (k, 2); ``zoom`` (x, y, half width): an inset of
    that square (e.g. around the target that decides coverage)."""
    drone_xy = np.asarray(drone_xy, dtype=float).reshape(-1, 2)
    initial = np.asarray(targets_initial, dtype=float).reshape(-1, 2)
    guesses = None if estimated is None else np.asarray(estimated, dtype=float).reshape(-1, 2)

    def draw(ax: Axes, inset: bool = False) -> None:
        _targets(ax, initial, targets_final, guesses, target_tracks)
        if not inset and labels is not None and len(labels) == len(initial) <= 40:
            for (x, y), text in zip(initial, labels, strict=True):
                ax.annotate(text, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
        if len(drone_xy):
            ax.plot(drone_xy[:, 0], drone_xy[:, 1], color="tab:blue", lw=1.5, label="drone path")
            ax.plot(*drone_xy[0], marker="^", color="tab:blue", ms=8, ls="", label="start")
            ax.plot(*drone_xy[-1], marker="*", color="tab:blue", ms=12, ls="", label="end")
        _circles(ax, circles)
        if not inset:
            ax.set_aspect("equal", adjustable="datalim")
            _finish(ax, "x (m)", "y (m)", title or "trajectory")

    if isinstance(target, Axes):
        draw(target)
        if zoom is not None:
            _zoom(target, target.inset_axes((0.62, 0.02, 0.36, 0.36)), zoom, draw)
        return target
    fig = Figure(figsize=(9.6, 6.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(2.3, 1.0))
    ax = fig.add_subplot(grid[:, 0])
    draw(ax)
    # The legend beside the map, where it hides nothing.
    legend = ax.get_legend()
    if legend is not None:
        legend.remove()
    side = fig.add_subplot(grid[0, 1])
    side.axis("off")
    side.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="upper left")
    if zoom is not None:
        _zoom(ax, fig.add_subplot(grid[1, 1]), zoom, draw)
    return save(fig, target)


def _targets(
    ax: Axes,
    initial: np.ndarray,
    targets_final: np.ndarray | None,
    guesses: np.ndarray | None,
    tracks: Sequence[np.ndarray],
) -> None:
    """The true targets (their tracks, start and end) and the drone's estimates."""
    for track in tracks:
        tr = np.asarray(track, dtype=float).reshape(-1, 2)
        ax.plot(tr[:, 0], tr[:, 1], color="tab:green", lw=0.6, alpha=0.5)
    label = "targets" if targets_final is None else "targets (start)"
    ax.scatter(
        initial[:, 0], initial[:, 1], marker="o", s=28, color="tab:green", label=label, zorder=3
    )
    if targets_final is not None:
        final = np.asarray(targets_final, dtype=float).reshape(-1, 2)
        ax.scatter(
            final[:, 0],
            final[:, 1],
            marker="s",
            s=24,
            facecolors="none",
            edgecolors="tab:green",
            label="targets (end)",
            zorder=3,
        )
    if guesses is not None and len(guesses):
        ax.scatter(
            guesses[:, 0],
            guesses[:, 1],
            marker="x",
            s=30,
            color="tab:orange",
            label="targets estimated by the drone (end)",
            zorder=4,
        )


def _circles(ax: Axes, circles: Sequence[CircleSpec]) -> None:
    theta = np.linspace(0.0, 2.0 * np.pi, 256)
    for c in circles:
        ax.plot(
            c.x + c.r * np.cos(theta),
            c.y + c.r * np.sin(theta),
            color=c.color,
            ls=c.linestyle,
            lw=1.2,
            label=f"{c.label} (r = {c.r:.2f} m)",
        )
        ax.plot(c.x, c.y, marker="+", color=c.color, ms=8, ls="")


def _zoom(ax: Axes, inset: Axes, zoom: tuple[float, float, float], draw: Any) -> None:
    """Draw the map again on ``inset``, limited to the square ``zoom`` = (x, y, half
    width), and mark that square on ``ax``."""
    x, y, half = zoom
    draw(inset, inset=True)
    inset.set_xlim(x - half, x + half)
    inset.set_ylim(y - half, y + half)
    inset.set_aspect("equal", adjustable="box")
    inset.tick_params(labelsize=6)
    inset.grid(True, alpha=0.3)
    inset.set_title(f"zoom ±{half:.2g} m: the farthest target", fontsize=8)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")


def plot_max_distance(
    target: Target,
    times: np.ndarray,
    max_distance: np.ndarray,
    optimal_radius: np.ndarray,
    *,
    footprint_radius: np.ndarray | None = None,
    max_range: Series | None = None,
    converge_time: float | None = None,
    title: str | None = None,
) -> Any:
    """Largest distance to a target vs the optimal radius over time (Figs. 6/8)."""

    def draw(ax: Axes) -> None:
        ax.plot(times, max_distance, color="tab:blue", lw=1.5, label="max distance to a target")
        ax.plot(times, optimal_radius, color="tab:red", ls="--", lw=1.2, label="optimal radius")
        if footprint_radius is not None:
            ax.plot(
                times,
                footprint_radius,
                color="tab:gray",
                ls=":",
                lw=1.2,
                label="camera footprint radius",
            )
        if max_range is not None and len(max_range[0]):
            ax.plot(
                max_range[0],
                max_range[1],
                color="tab:orange",
                lw=0.8,
                alpha=0.8,
                label="drone's max range estimate",
            )
        if converge_time is not None:
            ax.axvline(converge_time, color="k", lw=0.8, ls="-.", label="converged")
        _finish(ax, "time (s)", "distance (m)", title or "max distance vs optimum")

    return _draw(target, draw)


def plot_ratio(
    target: Target, times: np.ndarray, ratio: np.ndarray, *, converge_time: float | None = None
) -> Any:
    def draw(ax: Axes) -> None:
        ax.plot(times, ratio, color="tab:purple", lw=1.2, label="max distance / optimal radius")
        ax.axhline(1.0, color="k", lw=0.6)
        if converge_time is not None:
            ax.axvline(converge_time, color="k", lw=0.8, ls="-.", label="converged")
        _finish(ax, "time (s)", "ratio", "ratio to the optimum")

    return _draw(target, draw)


def plot_altitude(
    target: Target,
    times: np.ndarray,
    z: np.ndarray,
    *,
    z_goal: float | None = None,
    z_min: float | None = None,
    z_max: float | None = None,
) -> Any:
    """Altitude over time; the axis fitted to the flight and the goal (a limit is drawn
    only when it falls within that range)."""
    lo, hi = fitted_range([*np.asarray(z, dtype=float), *([] if z_goal is None else [z_goal])])

    def draw(ax: Axes) -> None:
        ax.plot(times, z, color="tab:blue", lw=1.5, label="altitude")
        for value, label, style in (
            (z_goal, "goal", "--"),
            (z_min, "z min", ":"),
            (z_max, "z max", ":"),
        ):
            if value is not None and lo <= value <= hi:
                ax.axhline(value, color="tab:gray", ls=style, lw=1.0, label=label)
        ax.set_ylim(lo, hi)
        _finish(ax, "time (s)", "z (m)", "altitude")

    return _draw(target, draw)


def fitted_range(
    values: Sequence[float], pad: float = 0.15, least: float = 0.2
) -> tuple[float, float]:
    """(low, high) around the finite ``values``: their span plus ``pad`` of it on each
    side, at least ``least`` wide; (0, 1) without a finite value."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return 0.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    margin = max((hi - lo) * pad, (least - (hi - lo)) / 2, 0.0)
    return lo - margin, hi + margin


def plot_rssi_ranges(
    target: str | Path | tuple[Axes, Axes],
    rssi: Mapping[str, Series],
    ranges: Mapping[str, Series],
    *,
    true_ranges: Mapping[str, Series] | None = None,
    max_beacons: int = 10,
) -> Any:
    """RSSI (top) and estimated 2D range (bottom) per beacon; at most ``max_beacons``."""
    ids = sorted(set(rssi) | set(ranges))
    shown = ids[:max_beacons]

    def draw(top: Axes, bottom: Axes) -> None:
        colors = [f"C{i % 10}" for i in range(len(shown))]
        for ident, color in zip(shown, colors, strict=True):
            if ident in rssi:
                t, v = rssi[ident]
                top.plot(t, v, color=color, lw=0.7, label=ident)
            if ident in ranges:
                t, v = ranges[ident]
                bottom.plot(t, v, color=color, lw=1.0, label=f"{ident} estimate")
            if true_ranges is not None and ident in true_ranges:
                t, v = true_ranges[ident]
                bottom.plot(t, v, color=color, lw=0.8, ls=":")
        more = f" (first {len(shown)} of {len(ids)})" if len(ids) > len(shown) else ""
        top.set_title(f"RSSI per beacon{more}")
        top.set_ylabel("RSSI (dBm)")
        bottom.set_title(
            "estimated 2D range per beacon" + (" (dotted: true)" if true_ranges else "")
        )
        bottom.set_ylabel("range (m)")
        bottom.set_xlabel("time (s)")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
        if shown:
            top.legend(fontsize=6, ncol=min(5, len(shown)), loc="best")

    if isinstance(target, tuple):
        draw(*target)
        return target
    fig, (top, bottom) = new_figure(7.0, 6.4, rows=2)
    draw(top, bottom)
    return save(fig, target)


def plot_estimate_error(
    target: Target,
    errors: Mapping[str, Series],
    *,
    converge_time: float | None = None,
    title: str | None = None,
) -> Any:
    """Mean target-position estimate error over time, one line per estimator."""

    """A log axis from the smallest positive error to the largest; an error of 0 (an exact
    estimate) is drawn on the axis' floor."""
    arrays = [np.asarray(e, dtype=float) for _t, e in errors.values()]
    values = np.concatenate(arrays) if arrays else np.empty(0)
    positive = values[np.isfinite(values) & (values > 0)]
    floor = float(positive.min()) / 1.5 if len(positive) else 1e-3
    ceiling = max(float(positive.max()) * 1.5 if len(positive) else 1.0, floor * 10)

    def draw(ax: Axes) -> None:
        for i, (label, (t, e)) in enumerate(errors.items()):
            shown = np.maximum(np.asarray(e, dtype=float), floor)
            ax.plot(t, shown, color=f"C{i}", lw=1.2, label=label)
        if converge_time is not None:
            ax.axvline(converge_time, color="k", lw=0.8, ls="-.", label="converged")
        ax.set_yscale("log")
        ax.set_ylim(floor, ceiling)
        _finish(ax, "time (s)", "mean position error (m)", title or "target estimate error")

    return _draw(target, draw)


def plot_timeline(
    target: str | Path,
    times: np.ndarray,
    modes: Sequence[str],
    dropped: np.ndarray,
    stale: np.ndarray,
    *,
    mode_order: Sequence[str],
    title: str | None = None,
) -> Path:
    """The drone's mode over time (top) and, below, its dropped inputs and the control
    ticks held for stale RSSI, each as the count since the start."""
    order = list(mode_order) + sorted(set(modes) - set(mode_order))
    used = [m for m in order if m in set(modes)]
    level = np.array([used.index(m) for m in modes], dtype=float)
    fig, (top, bottom) = new_figure(7.0, 5.0, rows=2)
    top.step(times, level, where="post", color="tab:blue", lw=1.5)
    top.set_yticks(range(len(used)), used, fontsize=7)
    top.set_ylim(-0.5, len(used) - 0.5)
    top.set_title(title or "mode, drops and stale ticks")
    top.grid(True, alpha=0.3)
    bottom.step(times, dropped, where="post", color="tab:red", lw=1.2, label="inputs dropped")
    bottom.step(
        times, stale, where="post", color="tab:orange", lw=1.2, label="ticks held: stale RSSI"
    )
    most = max(float(np.nanmax(dropped, initial=0)), float(np.nanmax(stale, initial=0)))
    bottom.set_ylim(bottom=0, top=max(1.0, most * 1.1))
    _finish(bottom, "time (s)", "count since start", "")
    return save(fig, target)
