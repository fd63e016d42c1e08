"""Welzl's smallest enclosing circle against brute force; triangle tests (paper, Fig. 3)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import shared.geometry as geometry
from shared.errors import RangecoverError
from shared.geometry import (
    Circle,
    GeometryError,
    circle_from_2,
    circle_from_3,
    is_obtuse,
    on_circle,
    smallest_enclosing_circle,
)

pytestmark = pytest.mark.pure

Pt = tuple[float, float]


def brute_force(points: list[Pt]) -> Circle:
    """The smallest of all circles on 1, 2 or 3 of the points that contains all of them."""
    candidates = [Circle(points[0][0], points[0][1], 0.0)]
    candidates += [circle_from_2(a, b) for a, b in itertools.combinations(points, 2)]
    for a, b, c in itertools.combinations(points, 3):
        circle = circle_from_3(a, b, c)
        if circle is not None:
            candidates.append(circle)
    # Containment up to rounding only: at 1e-9 a circle that misses a point by 8e-10 r
    # (two points 1e-4 apart, 5 m from a third) would beat the true, larger one.
    valid = [c for c in candidates if all(_inside(p, c, 1e-12) for p in points)]
    return min(valid, key=lambda c: c.r)


def _inside(p: Pt, c: Circle, rel: float) -> bool:
    return math.hypot(p[0] - c.x, p[1] - c.y) <= c.r * (1 + rel) + 1e-12 * (1 + abs(c.x) + abs(c.y))


def check_against_brute_force(points: list[Pt], seed: int = 0) -> Circle:
    got = smallest_enclosing_circle(points, seed=seed)
    want = brute_force(points)
    scale = 1.0 + max(abs(v) for p in points for v in p)
    # Containment: every point is inside the returned circle.
    for p in points:
        assert _inside(p, got, 1e-9), (p, got)
    # Minimality and exactness: same radius as the brute force, up to rounding.
    assert got.r == pytest.approx(want.r, rel=1e-9, abs=1e-12 * scale)
    # The smallest enclosing circle is unique, so the centres agree too.
    assert math.hypot(got.x - want.x, got.y - want.y) <= 1e-6 * want.r + 1e-11 * scale
    return got


coords = st.floats(-100.0, 100.0, allow_nan=False, allow_infinity=False)
grid = st.integers(-4, 4).map(float)


@settings(max_examples=300, deadline=None)
@example(points=[(0.0, 0.0), (0.0, 5.0), (0.0001, 0.0)], seed=0)
@given(st.lists(st.tuples(coords, coords), min_size=1, max_size=12), st.integers(0, 2**32))
def test_random_points_match_brute_force(points: list[Pt], seed: int) -> None:
    check_against_brute_force(points, seed)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(grid, grid), min_size=1, max_size=12))
def test_grid_points_with_duplicates_collinear_and_cocircular(points: list[Pt]) -> None:
    # A 9 × 9 integer grid makes duplicates, collinear triples and cocircular sets common.
    check_against_brute_force(points)


@settings(max_examples=150, deadline=None)
@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(0.01, 20),
    st.floats(-50, 50),
    st.lists(st.floats(-10, 10), min_size=1, max_size=12),
)
def test_collinear_points(
    x0: float, y0: float, scale: float, angle: float, ts: list[float]
) -> None:
    dx, dy = math.cos(angle) * scale, math.sin(angle) * scale
    points = [(x0 + t * dx, y0 + t * dy) for t in ts]
    got = check_against_brute_force(points)
    lo, hi = min(ts), max(ts)
    assert got.r == pytest.approx((hi - lo) * scale / 2, rel=1e-9, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(
    st.floats(-50, 50),
    st.floats(-50, 50),
    st.floats(0.1, 20),
    st.lists(st.floats(0, 2 * math.pi), min_size=3, max_size=12),
)
def test_points_on_a_circle(cx: float, cy: float, r: float, angles: list[float]) -> None:
    points = [(cx + r * math.cos(a), cy + r * math.sin(a)) for a in angles]
    got = check_against_brute_force(points)
    assert got.r <= r * (1 + 1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coords, coords), min_size=1, max_size=8), st.integers(1, 4))
def test_duplicates_change_nothing(points: list[Pt], copies: int) -> None:
    once = smallest_enclosing_circle(points)
    many = smallest_enclosing_circle(points * copies, seed=7)
    assert many.r == pytest.approx(once.r, rel=1e-9, abs=1e-12)
    assert many.x == pytest.approx(once.x, rel=1e-6, abs=1e-6)
    assert many.y == pytest.approx(once.y, rel=1e-6, abs=1e-6)


def test_one_and_two_points() -> None:
    assert smallest_enclosing_circle([(3.0, -2.0)]) == Circle(3.0, -2.0, 0.0)
    assert smallest_enclosing_circle([(1.0, 1.0)] * 5) == Circle(1.0, 1.0, 0.0)
    c = smallest_enclosing_circle([(0.0, 0.0), (6.0, 8.0)])
    assert c == pytest.approx(Circle(3.0, 4.0, 5.0))


def test_accepts_numpy_arrays_and_keeps_far_coordinates_precise() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 10, (50, 2))
    near = smallest_enclosing_circle(pts)
    far = smallest_enclosing_circle(pts + np.array([5e6, 4e6]))
    assert far.r == pytest.approx(near.r, rel=1e-8)
    assert far.x - 5e6 == pytest.approx(near.x, abs=1e-7)
    assert far.y - 4e6 == pytest.approx(near.y, abs=1e-7)


@pytest.mark.parametrize("n", [3, 100, 5000])
def test_python_and_numpy_paths_agree(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    pts = np.random.default_rng(n).normal(size=(n, 2)) * 4.0
    monkeypatch.setattr(geometry, "NUMPY_THRESHOLD", 1)
    vectorised = smallest_enclosing_circle(pts)
    monkeypatch.setattr(geometry, "NUMPY_THRESHOLD", 10**9)
    plain = smallest_enclosing_circle(pts)
    assert vectorised.r == pytest.approx(plain.r, rel=1e-12)
    assert vectorised.x == pytest.approx(plain.x, abs=1e-9)
    assert vectorised.y == pytest.approx(plain.y, abs=1e-9)


def test_large_input_is_exact_on_a_known_circle() -> None:
    # 100 000 points inside the unit disk, plus three on its boundary forming an acute
    # triangle: the answer is the unit circle. No recursion, so no recursion limit.
    rng = np.random.default_rng(5)
    rho = np.sqrt(rng.uniform(0, 0.99, 100_000))
    phi = rng.uniform(0, 2 * np.pi, 100_000)
    inner = np.column_stack([rho * np.cos(phi), rho * np.sin(phi)])
    rim = np.array([[math.cos(a), math.sin(a)] for a in (0.3, 2.4, 4.3)])
    pts = np.vstack([inner, rim]) * 7.0 + np.array([100.0, -50.0])
    c = smallest_enclosing_circle(pts, seed=11)
    assert c.r == pytest.approx(7.0, rel=1e-12)
    assert (c.x, c.y) == pytest.approx((100.0, -50.0), abs=1e-9)
    assert sorted(on_circle(pts, c)) == [100_000, 100_001, 100_002]


def test_same_seed_same_circle_any_seed_same_answer() -> None:
    pts = np.random.default_rng(9).uniform(-5, 5, (300, 2))
    a = smallest_enclosing_circle(pts, seed=1)
    assert smallest_enclosing_circle(pts, seed=1) == a
    b = smallest_enclosing_circle(pts, seed=2)
    assert b.r == pytest.approx(a.r, rel=1e-12)


@pytest.mark.parametrize(
    "points",
    [
        [],
        [(0.0, math.nan)],
        [(0.0, 0.0), (math.inf, 1.0)],
        [(1.0, 2.0, 3.0)],
        np.zeros((3, 3)),
        [("a", "b")],
    ],
)
def test_bad_points_raise_a_clear_error(points: object) -> None:
    with pytest.raises(GeometryError) as info:
        smallest_enclosing_circle(points)  # type: ignore[arg-type]
    assert isinstance(info.value, RangecoverError)
    assert isinstance(info.value, ValueError)
    assert "points" in str(info.value)


def test_nan_error_names_the_point() -> None:
    with pytest.raises(GeometryError, match=r"points\[2\]"):
        smallest_enclosing_circle([(0.0, 0.0), (1.0, 1.0), (math.nan, 0.0)])


# --- the helpers -------------------------------------------------------------------


def test_circle_from_2_and_3() -> None:
    assert circle_from_2((0, 0), (2, 0)) == Circle(1.0, 0.0, 1.0)
    c = circle_from_3((1, 0), (-1, 0), (0, 1))
    assert c is not None
    assert c == pytest.approx(Circle(0.0, 0.0, 1.0))
    assert circle_from_3((0, 0), (1, 1), (2, 2)) is None
    assert circle_from_3((0, 0), (0, 0), (2, 2)) is None
    assert circle_from_3((1, 1), (1, 1), (1, 1)) is None


@settings(max_examples=200, deadline=None)
@given(st.tuples(coords, coords), st.tuples(coords, coords), st.tuples(coords, coords))
@example((1.0, 0.0), (1.8107057794973308e-12, 2.0), (0.0, 2.0))  # b, c 1.8e-12 apart
def test_circle_from_3_passes_through_its_points(a: Pt, b: Pt, c: Pt) -> None:
    circle = circle_from_3(a, b, c)
    if circle is None:
        cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        sides = (math.dist(a, b), math.dist(a, c), math.dist(b, c))
        # Collinear up to rounding, or two points (nearly) coincident.
        collinear = abs(cross) <= 1e-13 * (sides[0] ** 2 + sides[1] ** 2)
        assert collinear or min(sides) <= 1e-8 * max(sides)
        return
    for p in (a, b, c):
        assert math.dist(p, circle.center) <= circle.r
        assert math.dist(p, circle.center) == pytest.approx(circle.r, rel=1e-6, abs=1e-9)


def test_right_triangle_is_not_obtuse() -> None:
    assert not is_obtuse((0, 0), (1, 0), (0, 1))
    assert not is_obtuse((0, 1), (0, 0), (1, 0))
    # Thales: a diameter and any third point on the circle make a right angle, computed
    # here with rounding errors; it must still count as right, not obtuse.
    for t in np.linspace(0.1, 3.0, 25):
        a, b = (5.0 + 3.0, 2.0), (5.0 - 3.0, 2.0)
        c = (5.0 + 3.0 * math.cos(t), 2.0 + 3.0 * math.sin(t))
        assert not is_obtuse(a, b, c)


def test_obtuse_and_acute_triangles() -> None:
    assert is_obtuse((0, 0), (4, 0), (1, 0.5))
    assert is_obtuse((1, 0.5), (0, 0), (4, 0))
    assert not is_obtuse((0, 0), (2, 0), (1, math.sqrt(3)))  # equilateral
    assert not is_obtuse((0, 0), (4, 0), (2, 2.0001))  # angle at the apex just below 90°
    assert is_obtuse((0, 0), (4, 0), (2, 1.9999))  # angle at the apex just above 90°


def test_degenerate_triangles() -> None:
    # Three distinct collinear points: a 180° angle at the middle one.
    assert is_obtuse((0, 0), (1, 0), (3, 0))
    # Two coincident points: no defined angle, reported as not obtuse (documented).
    assert not is_obtuse((0, 0), (0, 0), (3, 0))


def _figure3() -> tuple[list[Pt], Circle]:
    """The idea of the paper's Figure 3: s1, s2, s3 on a circle around P1 = (0, 0) with
    an obtuse angle at s1, and s4 inside it."""
    r = 5.0
    s1 = (r * math.cos(math.radians(90)), r * math.sin(math.radians(90)))
    s2 = (r * math.cos(math.radians(160)), r * math.sin(math.radians(160)))
    s3 = (r * math.cos(math.radians(20)), r * math.sin(math.radians(20)))
    s4 = (0.5, -4.2)
    return [s1, s2, s3, s4], Circle(0.0, 0.0, r)


def test_figure3_circle_through_an_obtuse_triangle_is_not_the_smallest() -> None:
    points, green = _figure3()
    s1, s2, s3, _ = points
    assert all(_inside(p, green, 1e-12) for p in points)
    assert sorted(on_circle(points, green)) == [0, 1, 2]
    assert is_obtuse(s1, s2, s3)
    # Moving the centre slightly toward s1 (the vertex of the obtuse angle) shrinks the
    # largest distance: the green circle is not the smallest.
    moved = (green.x + 0.01 * s1[0], green.y + 0.01 * s1[1])
    assert max(math.dist(moved, p) for p in points) < green.r
    red = smallest_enclosing_circle(points)
    assert red.r < green.r - 0.1
    assert red.r == pytest.approx(brute_force(points).r, rel=1e-12)
    # At the smallest circle, the points on it are two ends of a diameter or contain a
    # non-obtuse triangle (condition (7) or (8) of the paper).
    on = [points[i] for i in on_circle(points, red)]
    assert len(on) >= 2
    diameter = any(
        math.dist(a, b) == pytest.approx(2 * red.r) for a, b in itertools.combinations(on, 2)
    )
    acute = any(not is_obtuse(a, b, c) for a, b, c in itertools.combinations(on, 3))
    assert diameter or acute


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(coords, coords), min_size=3, max_size=10, unique=True))
def test_smallest_circle_satisfies_the_papers_conditions(points: list[Pt]) -> None:
    # Conditions (7)/(8): on the smallest circle lie two antipodal points or three forming
    # a non-obtuse triangle.
    c = smallest_enclosing_circle(points)
    on = [points[i] for i in on_circle(points, c, tol=1e-7 * max(c.r, 1.0))]
    assert len(on) >= 2
    diameter = any(
        math.dist(a, b) >= 2 * c.r * (1 - 1e-7) for a, b in itertools.combinations(on, 2)
    )
    acute = any(not is_obtuse(a, b, p, rel_tol=1e-6) for a, b, p in itertools.combinations(on, 3))
    assert diameter or acute


def test_on_circle_tolerance() -> None:
    pts = [(1.0, 0.0), (0.0, 0.95), (-1.0, 0.0)]
    c = Circle(0.0, 0.0, 1.0)
    assert on_circle(pts, c) == (0, 2)
    assert on_circle(pts, c, tol=0.06) == (0, 1, 2)
    with pytest.raises(GeometryError, match="tol"):
        on_circle(pts, c, tol=-1.0)


def test_circle_contains() -> None:
    c = Circle(0.0, 0.0, 2.0)
    assert c.contains((2.0, 0.0))
    assert not c.contains((2.0001, 0.0))
    assert c.center == (0.0, 0.0)
