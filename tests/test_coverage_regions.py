"""The 95 % regions the camera must hold (drone.strategies.coverage)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.strategies.coverage import K95, BestView, best_view, confidence, reach, region_radius

pytestmark = pytest.mark.pure


def test_the_region_is_the_95_percent_ellipse_and_reaches_past_the_estimate() -> None:
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]]])  # σ 2 m along x, 1 m along y
    assert region_radius(cov)[0] == pytest.approx(K95 * 2.0)
    assert math.isclose(K95, math.sqrt(5.991), rel_tol=1e-3)
    got = reach(np.array([[3.0, 4.0]]), cov, np.array([True]), (0.0, 0.0), np.array([5.0]), 2.0)
    assert got[0] == pytest.approx(5.0 + K95 * 2.0)


def test_an_open_rival_basin_and_an_unplaced_target_reach_farther() -> None:
    cov = np.array([np.eye(2) * 0.01, np.eye(2) * 0.01])
    points = np.array([[1.0, 0.0], [2.0, 0.0]])
    rivals = np.array([[-6.0, 0.0], [np.nan, np.nan]])
    got = reach(points, cov, np.array([True, False]), (0.0, 0.0), np.array([1.0, 3.0]), 2.5, rivals)
    assert got[0] == pytest.approx(6.0 + K95 * 0.1)  # the rival is the farther place
    assert got[1] == pytest.approx(3.0 * 2.5)  # unplaced: its range times the factor


def test_confidence_is_the_chance_every_target_is_in_the_disc() -> None:
    cov = np.array([np.eye(2) * 1.0, np.eye(2) * 1.0])
    points = np.array([[3.0, 0.0], [0.0, -3.0]])
    placed = np.array([True, True])
    # each target's far edge at the disc's rim: 1/2 each, independent
    assert confidence(points, cov, placed, (0.0, 0.0), 3.0) == pytest.approx(0.25)
    assert confidence(points, cov, placed, (0.0, 0.0), 3.0 + 10.0) == pytest.approx(1.0)
    assert confidence(points, cov, np.array([True, False]), (0.0, 0.0), 30.0) is None


def test_the_best_view_leans_toward_the_target_known_worst() -> None:
    # Two targets 10 m apart in a disc of radius 7: one known to 0.1 m, one to 3 m. Over
    # their centre the second is in view with probability 0.75; moving toward it until
    # the first is 3 σ from the rim, 0.89.
    cov = np.array([np.eye(2) * 0.01, np.eye(2) * 9.0])
    points = np.array([[0.0, 0.0], [10.0, 0.0]])
    placed = np.array([True, True])
    centre = (5.0, 0.0)
    at = best_view(points, cov, placed, 7.0, [centre])
    assert at is not None
    assert 6.5 < at[0] < 6.9 and abs(at[1]) < 0.05
    best = confidence(points, cov, placed, at, 7.0)
    assert best is not None and best > 0.88
    assert best > (confidence(points, cov, placed, centre, 7.0) or 1.0) + 0.1
    # a local optimum: no step of 5 cm does better
    for dx, dy in ((0.05, 0.0), (-0.05, 0.0), (0.0, 0.05), (0.0, -0.05)):
        assert (confidence(points, cov, placed, (at[0] + dx, at[1] + dy), 7.0) or 0.0) <= best
    assert best_view(points, cov, np.array([True, False]), 7.0, [centre]) is None


def test_the_best_view_is_searched_again_only_after_its_interval() -> None:
    cov = np.array([np.eye(2) * 0.01, np.eye(2) * 9.0])
    points = np.array([[0.0, 0.0], [10.0, 0.0]])
    placed = np.array([True, True])
    view = BestView(every_s=1.0)
    first = view(0.0, points, cov, placed, 7.0, None, (5.0, 0.0), (5.0, 0.0))
    moved = points + np.array([0.0, 3.0])
    assert view(0.5, moved, cov, placed, 7.0, None, (5.0, 3.0), first) == first
    later = view(1.0, moved, cov, placed, 7.0, None, (5.0, 3.0), first)
    assert later[1] == pytest.approx(3.0, abs=0.05)
    view.reset()
    unplaced = np.array([True, False])
    assert view(1.1, points, cov, unplaced, 7.0, None, (5.0, 0.0), first) == (5.0, 0.0)
