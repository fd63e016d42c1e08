"""``python -m bench stop_evidence``: the best-case evidence for rest over a walk that
stopped, read from a hovering drone."""

from __future__ import annotations

import numpy as np
import pytest

from bench.stop_evidence import TIMES_S, evidence, first_time

pytestmark = pytest.mark.pure

DRONE = np.array([0.0, 0.0, 5.0])


def test_a_walk_along_the_range_grows_as_the_cube_of_the_time() -> None:
    targets = np.array([[3.0, 0.0]])
    radial = evidence(DRONE, targets, np.array([[0.1, 0.0]]), 2.0)
    assert (np.diff(radial) > 0).all()
    at = {float(t): v for t, v in zip(TIMES_S, radial, strict=True)}
    # a ramp less its mean: Σ (τ − τ̄)² grows as T³
    assert at[20.0] / at[10.0] == pytest.approx(8.0, rel=0.02)
    # 0.1 m/s along a 3 m ground range from 5 m up, 2 dB: by hand
    g = 10.0 * 2.0 / np.log(10.0) * 3.0 / 34.0
    tau = np.arange(0.0, 10.0, 0.1)
    expected = (g * 0.1) ** 2 * ((tau - tau.mean()) ** 2).sum() / (2.0 * 2.0**2)
    assert at[10.0] == pytest.approx(expected, rel=1e-9)


def test_a_walk_across_the_range_or_none_tells_nothing_from_a_hovering_drone() -> None:
    targets = np.array([[3.0, 0.0]])
    assert np.allclose(evidence(DRONE, targets, np.array([[0.0, 0.1]]), 2.0), 0.0, atol=1e-12)
    assert np.allclose(evidence(DRONE, targets, np.zeros((1, 2)), 2.0), 0.0)
    assert first_time(np.zeros(len(TIMES_S)), 8.0) == np.inf


def test_no_one_walker_of_several_counts_for_more_than_half() -> None:
    fast = np.array([[1.0, 0.0], [0.05, 0.0]])
    targets = np.array([[3.0, 0.0], [0.0, 3.0]])  # the second walks across its range
    capped = evidence(DRONE, targets, fast, 2.0)
    assert capped.max() == pytest.approx(4.0)
    alone = evidence(DRONE, targets[:1], fast[:1], 2.0)
    assert alone.max() > 100.0
