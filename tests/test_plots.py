"""Every plot function writes a valid PNG with content, or draws on the Axes it is given."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from groundstation.analysis import plots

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
