"""Algorithm 1 of the paper: eq. (6), Λ, sgn, and the stop conditions (7) and (8)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import pytest

from drone.ranging import Range
from drone.strategies import STRATEGIES, UnknownStrategyError, make_strategy
from drone.strategies.base import StrategyConfig, View
from drone.strategies.paper import (
    PaperStrategy,
    condition_7,
    condition_8,
    navigation_law,
    saturation,
    sgn,
)
from drone.vehicle import Pose
from shared.errors import RangecoverError
from shared.scenario import Scenario, parse_scenario

pytestmark = pytest.mark.pure

Point = tuple[float, float]


def scenario(**targets: object) -> Scenario:
    return parse_scenario({"targets": {"count": 4, **targets}}, "test.toml")


class FakeLocator:
    def __init__(self, positions: Mapping[str, Point | None]) -> None:
        self.positions = dict(positions)
        self.asked: list[str] = []

    def estimate(self, beacon: str) -> Point | None:
        self.asked.append(beacon)
        return self.positions.get(beacon)

    def estimates(self, beacons: Iterable[str]) -> dict[str, Point | None]:
        return {b: self.estimate(b) for b in beacons}


def view_at(drone: Point, targets: Mapping[str, Point], rates: float = 0.0) -> View:
    ranges = sorted(
        ((b, Range(math.dist(drone, p), rates, 0.0)) for b, p in targets.items()),
        key=lambda item: (-item[1].d, item[0]),
    )
    return View(0.0, Pose(drone[0], drone[1], 5.0, 0.0), tuple(ranges), FakeLocator(targets))


def on_circle(center: Point, radius: float, degrees: float) -> Point:
    a = math.radians(degrees)
    return (center[0] + radius * math.cos(a), center[1] + radius * math.sin(a))


# -- eq. (6) ------------------------------------------------------------------------


def test_sgn() -> None:
    assert (sgn(2.0), sgn(0.0), sgn(-1e-300)) == (1.0, 0.0, -1.0)


def test_saturation_linear_then_saturated() -> None:
    assert saturation(0.05, 1.0, 0.1) == pytest.approx(0.05)
    assert saturation(0.1, 2.0, 0.1) == pytest.approx(0.2)
    assert saturation(7.0, 1.0, 0.1) == pytest.approx(0.1)
    assert saturation(-7.0, 3.0, 0.1) == pytest.approx(-0.3)


def test_law_sign_and_magnitude() -> None:
    # far away (Λ saturated at γδ = 0.1): turn left while d grows or shrinks slower
    # than 0.1 m/s, right when it shrinks faster, not at all at exactly −0.1 m/s.
    assert navigation_law(5.0, 0.3, 1.0, 1.0, 0.1, 1.0) == 1.0
    assert navigation_law(5.0, -0.05, 1.0, 1.0, 0.1, 1.0) == 1.0
    assert navigation_law(5.0, -0.3, 1.0, 1.0, 0.1, 1.0) == -1.0
    assert navigation_law(5.0, -0.1, 1.0, 1.0, 0.1, 1.0) == 0.0
    assert navigation_law(5.0, -0.3, 1.0, 1.0, 0.1, 0.25) == -0.25
    # inside d0 the sign of Λ flips: Λ(−0.5) = −0.1
    assert navigation_law(0.5, 0.05, 1.0, 1.0, 0.1, 1.0) == -1.0


# -- condition (7) --------------------------------------------------------------------


def test_condition_7_at_the_midpoint_of_a_diameter() -> None:
    s1, s2 = (-3.0, 0.0), (3.0, 0.0)
    assert condition_7([3.0, 3.0, 2.0, 1.0], s1, s2, 0.2)
    assert condition_7([3.0, 2.85, 2.0], s1, s2, 0.2)  # within the threshold


def test_condition_7_fails_off_the_midpoint_or_with_bad_estimates() -> None:
    s1, s2 = (-3.0, 0.0), (3.0, 0.0)
    assert not condition_7([3.5, 2.5, 1.0], s1, s2, 0.2)
    assert not condition_7([3.0, 3.0, 1.0], s1, (2.0, 0.0), 0.2)  # ½‖s1 − s2‖ = 2.5
    assert not condition_7([3.0, 3.0, 1.0], s1, None, 0.2)
    assert not condition_7([3.0, 3.0, 3.0], s1, s2, 0.2)  # d3 < d1 is strict
    assert not condition_7([3.0], s1, s2, 0.2)


# -- condition (8) --------------------------------------------------------------------


def test_condition_8_obtuse_triangle_of_figure_3_is_not_a_stop() -> None:
    # s1, s2, s3 on the circle of radius 5 round P1 = (0, 0), obtuse at s1 (120°);
    # the others inside. The circle can be shrunk toward s1: not the smallest.
    center = (0.0, 0.0)
    s1, s2, s3 = on_circle(center, 5, 90), on_circle(center, 5, 30), on_circle(center, 5, 150)
    s4 = (0.0, -3.0)
    distances = [math.dist(center, s) for s in (s1, s2, s3, s4)]
    assert not condition_8(distances, [s1, s2, s3, s4], 0.2)


def test_condition_8_acute_triangle_is_a_stop() -> None:
    center = (0.0, 0.0)
    s2, s3, s4 = on_circle(center, 5, 30), on_circle(center, 5, 150), on_circle(center, 5, 270)
    s1 = (0.0, 2.0)
    pts = [s2, s3, s4, s1]
    distances = [math.dist(center, s) for s in pts]
    assert condition_8(distances, pts, 0.2)
    # a fourth point on the circle making every triple with it obtuse does not matter:
    # one non-obtuse triple suffices
    s5 = on_circle(center, 5, 100)
    assert condition_8([5.0, 5.0, 5.0, 5.0, 2.0], [s5, s2, s3, s4, s1], 0.2)


def test_condition_8_needs_three_within_the_threshold_and_their_estimates() -> None:
    center = (0.0, 0.0)
    s2, s3, s4 = on_circle(center, 5, 30), on_circle(center, 5, 150), on_circle(center, 5, 270)
    assert not condition_8([5.0, 5.0, 4.7], [s2, s3, s4], 0.2)
    assert condition_8([5.0, 4.9, 4.81], [s2, s3, s4], 0.2)
    assert not condition_8([5.0, 5.0, 5.0], [s2, None, s4], 0.2)
    assert not condition_8([5.0, 5.0], [s2, s3], 0.2)


# -- the strategy ---------------------------------------------------------------------


def test_strategy_navigates_toward_the_farthest_at_full_speed() -> None:
    strategy = make_strategy("paper", scenario())
    targets = {"a": (1.0, 1.0), "b": (8.0, 9.0), "c": (2.0, 5.0)}
    plan = strategy.plan(view_at((0.0, 0.0), targets, rates=0.3))
    assert plan.farthest == "b"
    assert not plan.converged
    assert (plan.command.u, plan.command.v, plan.command.w) == (1.0, 0.5, 0.0)


def test_strategy_estimates_only_the_k_farthest() -> None:
    strategy = make_strategy("paper", scenario())
    targets = {f"t{i}": (float(i), 0.5 * i) for i in range(1, 9)}
    view = view_at((0.0, 0.0), targets)
    strategy.plan(view)
    assert isinstance(view.locator, FakeLocator)
    assert sorted(view.locator.asked) == ["t4", "t5", "t6", "t7", "t8"]


def test_strategy_stops_at_the_centre_and_asks_the_altitude_of_eq_2() -> None:
    strategy = make_strategy("paper", scenario())
    targets = {"a": (-3.0, 0.0), "b": (3.0, 0.0), "c": (0.0, 1.0)}
    plan = strategy.plan(view_at((0.0, 0.0), targets))
    assert plan.converged
    assert (plan.command.u, plan.command.v, plan.command.w) == (0.0, 0.0, 0.0)
    # φ = π/2: r = z·tan(π/4) = z, so z = d1 = 3, clamped to z_min = 2 .. z_max = 30
    assert plan.altitude_m == pytest.approx(3.0)
    assert plan.radius_m == pytest.approx(3.0)
    assert plan.center == (0.0, 0.0)


def test_altitude_is_clamped_to_the_allowed_range() -> None:
    config = StrategyConfig.from_scenario(scenario())
    assert config.altitude_for(0.5) == 2.0
    assert config.altitude_for(100.0) == 30.0


def test_mobile_group_follows_without_stopping() -> None:
    strategy = make_strategy("paper", scenario(speed_range=[0.0, 0.2]))
    assert strategy.config.mobile
    targets = {"a": (-3.0, 0.0), "b": (3.0, 0.0), "c": (0.0, 1.0)}
    view = view_at((0.0, 0.0), targets)
    plan = strategy.plan(view)
    assert not plan.converged and plan.command.v == 0.5
    assert isinstance(view.locator, FakeLocator) and view.locator.asked == []


def test_registry_and_unknown_name() -> None:
    assert STRATEGIES["paper"] is PaperStrategy
    with pytest.raises(UnknownStrategyError) as info:
        make_strategy("nope", scenario(), "--strategy")
    assert isinstance(info.value, RangecoverError)
    known = ", ".join(STRATEGIES)
    assert "pursuit" in STRATEGIES
    assert str(info.value) == f"test.toml: --strategy = 'nope': unknown strategy (known: {known})"
