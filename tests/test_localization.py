"""Least-squares (and EKF-refined) target positions from ranges and the drone's path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.localization import Localizer, LocalizerConfig
from drone.ranging import Range
from drone.vehicle import Pose

pytestmark = pytest.mark.pure

TARGETS = {"a": (3.0, 7.0), "b": (-2.0, 4.0), "c": (8.0, -1.0)}


def circle_path(n: int, radius: float = 2.0) -> list[tuple[float, float]]:
    return [(radius * math.cos(0.05 * i), radius * math.sin(0.05 * i)) for i in range(n)]


def feed(
    loc: Localizer, path: list[tuple[float, float]], noise: float = 0.0, seed: int = 0
) -> None:
    rng = np.random.default_rng(seed)
    for p in path:
        ranges = {}
        for b, s in TARGETS.items():
            d = math.dist(p, s) + (rng.normal(0.0, noise) if noise else 0.0)
            ranges[b] = Range(d, 0.0, noise * noise)
        loc.add(Pose(p[0], p[1], 5.0, 0.0), ranges)


def test_converges_exactly_on_a_curved_path_without_noise() -> None:
    loc = Localizer()
    feed(loc, circle_path(60))
    for b, s in TARGETS.items():
        est = loc.estimate(b)
        assert est is not None
        assert est == pytest.approx(s, abs=1e-6)


def test_straight_path_gives_no_estimate_then_a_turn_does() -> None:
    loc = Localizer()
    straight = [(0.1 * i, 0.0) for i in range(100)]
    feed(loc, straight)
    assert loc.spread_m("a") == pytest.approx(0.0, abs=1e-6)
    assert loc.estimate("a") is None  # (3, 7) and its mirror (3, −7) fit equally well
    turn = [(10.0, 0.1 * i) for i in range(1, 40)]
    feed(loc, turn)
    assert loc.spread_m("a") > 0.3
    assert loc.estimate("a") == pytest.approx(TARGETS["a"], abs=1e-6)


def test_a_target_joining_late_or_missing_steps_uses_only_its_own_rows() -> None:
    loc = Localizer()
    path = circle_path(80)
    for i, p in enumerate(path):
        ranges = {
            b: Range(math.dist(p, s), 0.0, 0.0)
            for b, s in TARGETS.items()
            if not (b == "b" and i < 20) and not (b == "c" and i % 3 == 0)
        }
        loc.add(Pose(p[0], p[1], 5.0, 0.0), ranges)
    for b, s in TARGETS.items():
        assert loc.estimate(b) == pytest.approx(s, abs=1e-6)


def test_forget_drops_the_history() -> None:
    loc = Localizer()
    feed(loc, circle_path(60))
    loc.forget("a")
    assert loc.estimate("a") is None
    assert loc.estimates(["a", "b"])["b"] == pytest.approx(TARGETS["b"], abs=1e-6)
    assert loc.estimate("never-heard") is None


@pytest.mark.parametrize("refine", [False, True])
def test_noisy_ranges_converge_near_the_truth(refine: bool) -> None:
    loc = Localizer(LocalizerConfig(refine=refine))
    feed(loc, circle_path(400, radius=3.0), noise=0.2, seed=5)
    for b, s in TARGETS.items():
        est = loc.estimate(b)
        assert est is not None
        assert math.dist(est, s) < 0.3, (b, est, s)
