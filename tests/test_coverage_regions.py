"""The 95 % regions the camera must hold (drone.strategies.coverage)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.strategies.coverage import K95, confidence, reach, region_radius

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
