"""Every plot function writes a valid PNG with content, or draws on the Axes it is given."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from groundstation.analysis import plots

pytestmark = pytest.mark.pure

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_png_with_content(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        pixels = np.asarray(image.convert("L"), dtype=float)
    assert pixels.shape[0] > 200 and pixels.shape[1] > 200
    # A blank figure is one colour: a plot has lines, text and several grey levels.
    assert pixels.std() > 5.0
    assert len(np.unique(pixels)) > 20
    assert (pixels < 128).mean() > 0.003  # some dark ink


def test_a_blank_figure_fails_the_content_check(tmp_path: Path) -> None:
    fig = Figure(figsize=(6.4, 4.8))
    FigureCanvasAgg(fig)
    path = plots.save(fig, tmp_path / "blank.png")
    with pytest.raises(AssertionError):
        assert_png_with_content(path)


T = np.linspace(0.0, 20.0, 201)
RNG = np.random.default_rng(3)
TARGETS = RNG.uniform(0, 10, size=(6, 2))


def test_trajectory(tmp_path: Path) -> None:
    path = np.column_stack([np.linspace(0, 5, 50), np.linspace(0, 5, 50) ** 0.5])
    circles = [
        plots.CircleSpec(5, 5, 4, "optimal"),
        plots.CircleSpec(5, 4, 5, "footprint", "tab:blue", "--"),
    ]
    out = plots.plot_trajectory(
        tmp_path / "traj.png",
        path,
        TARGETS,
        TARGETS + 1.0,
        circles,
        target_tracks=[np.array([t, t + 1.0]) for t in TARGETS],
        labels=[f"b{i}" for i in range(6)],
    )
    assert out == tmp_path / "traj.png"
    assert_png_with_content(out)


def test_time_series(tmp_path: Path) -> None:
    dist = 7.0 - 0.25 * T
    files = [
        plots.plot_max_distance(
            tmp_path / "max.png",
            T,
            dist,
            np.full_like(T, 2.0),
            footprint_radius=np.full_like(T, 5.0),
            max_range=(T, dist + 0.1),
            converge_time=12.0,
        ),
        plots.plot_ratio(tmp_path / "ratio.png", T, dist / 2.0, converge_time=12.0),
        plots.plot_altitude(tmp_path / "z.png", T, 5.0 + 0.1 * T, z_goal=7.0, z_min=2, z_max=30),
        plots.plot_estimate_error(
            tmp_path / "err.png", {"a": (T, np.exp(-T)), "b": (T, 0.1 + 0 * T)}, converge_time=5.0
        ),
    ]
    for f in files:
        assert_png_with_content(f)


def test_rssi_and_ranges_show_at_most_the_first_beacons(tmp_path: Path) -> None:
    rssi = {f"b{i:02d}": (T, -50.0 - i - np.sin(T)) for i in range(30)}
    ranges = {f"b{i:02d}": (T, 3.0 + i * 0.1 + 0 * T) for i in range(30)}
    out = plots.plot_rssi_ranges(
        tmp_path / "rr.png", rssi, ranges, true_ranges=ranges, max_beacons=5
    )
    assert_png_with_content(out)
    _fig, (top, bottom) = plots.new_figure(rows=2)
    assert plots.plot_rssi_ranges((top, bottom), rssi, ranges, max_beacons=5) == (top, bottom)
    assert len(top.get_lines()) == 5 and "first 5 of 30" in top.get_title()


def test_drawing_on_given_axes(tmp_path: Path) -> None:
    fig, (ax,) = plots.new_figure()
    assert plots.plot_max_distance(ax, T, T, T) is ax
    assert len(ax.get_lines()) == 2
    assert_png_with_content(plots.save(fig, tmp_path / "ax.png"))


def axes() -> plots.Axes:
    fig = Figure(figsize=(6.4, 4.8))
    FigureCanvasAgg(fig)
    return fig.add_subplot(1, 1, 1)


def test_trajectory_shows_estimates_and_a_zoom_inset() -> None:
    ax = axes()
    truth = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 3.0]])
    guesses = truth + 0.05
    plots.plot_trajectory(
        ax, np.array([[2.0, -3.0], [2.0, 1.0]]), truth, estimated=guesses, zoom=(4.0, 0.0, 0.2)
    )
    labels = [c.get_label() for c in ax.collections]
    assert "targets estimated by the drone (end)" in labels
    (inset,) = ax.child_axes
    assert inset.get_xlim() == pytest.approx((3.8, 4.2))
    assert inset.get_ylim() == pytest.approx((-0.2, 0.2))
    inset_points = np.concatenate([c.get_offsets() for c in inset.collections])
    assert any(np.allclose(p, [4.05, 0.05]) for p in inset_points)  # the estimate is there


def test_altitude_axis_fits_the_flight() -> None:
    ax = axes()
    t = np.linspace(0.0, 20.0, 50)
    z = np.where(t < 10, 5.0, 5.0 - 0.07 * (t - 10))  # 5 -> 4.3 m
    plots.plot_altitude(ax, t, z, z_goal=4.3, z_min=2.0, z_max=30.0)
    lo, hi = ax.get_ylim()
    assert 4.0 < lo < 4.3 and 5.0 < hi < 5.3
    assert {line.get_label() for line in ax.lines} == {"altitude", "goal"}  # limits off-range


def test_estimate_error_axis_spans_the_errors() -> None:
    ax = axes()
    t = np.linspace(0.0, 10.0, 11)
    plots.plot_estimate_error(ax, {"a": (t, np.linspace(1.0, 0.01, 11)), "b": (t, np.zeros(11))})
    assert ax.get_yscale() == "log"
    lo, hi = ax.get_ylim()
    assert lo == pytest.approx(0.01 / 1.5) and hi == pytest.approx(1.5)
    assert np.allclose(ax.lines[1].get_ydata(), lo)  # exact estimates on the floor


def test_timeline_of_modes_drops_and_stale_ticks(tmp_path: Path) -> None:
    t = np.arange(0.0, 10.0, 0.5)
    modes = ["NAVIGATING"] * 10 + ["HOLDING"] * 4 + ["NAVIGATING"] * 2 + ["HOVERING"] * 4
    dropped = np.cumsum(np.arange(20) % 3 == 0).astype(float)
    stale = np.cumsum(np.arange(20) > 15).astype(float)
    path = plots.plot_timeline(
        tmp_path / "timeline.png", t, modes, dropped, stale,
        mode_order=["IDLE", "NAVIGATING", "HOVERING", "HOLDING"],
    )  # fmt: skip
    assert_png_with_content(path)
