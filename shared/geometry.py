"""Plane geometry: Welzl's smallest enclosing circle and the triangle tests of the paper.

:func:`smallest_enclosing_circle` is Welzl's randomised algorithm (Welzl 1991, the paper's
reference [11]) in its iterative form: shuffle the points with a seeded generator, then
grow the circle point by point; when a point falls outside, it must lie on the boundary
of the circle of the points seen so far, and the same step is repeated with one, then
two boundary points fixed. Expected time is linear in the number of points, there is no
recursion (so no recursion limit at 100 000 points), and the same seed always gives the
same answer.

Numerical care:

- the points are shifted so that their bounding box is centred on the origin, so that
  coordinates far from the origin (UTM-like values) lose no precision in the circle
  formulas;
- the radius of a circle built from two or three points is the largest distance from
  its centre to those points, so the points that define a circle are always inside it;
- containment uses a relative epsilon: ``|p - c| <= r (1 + REL_EPS)``;
- three (nearly) collinear boundary points fall back to the circle on the farthest pair.

The answer is exact up to rounding: its radius is within a few ulps (relative) of the true
smallest radius, and every input point is inside it up to ``REL_EPS`` (relative).

For large inputs the containment scans are vectorised with numpy (in growing chunks, so
that finding a violator early costs little); below :data:`NUMPY_THRESHOLD` points the
plain-Python loop over Python floats is faster and is used instead (see
``python -m bench welzl``).

:func:`in_polygon` is the point-in-polygon test of the geofence (scenario and drone).

The triangle tests serve the stop condition (8) of the paper: at the smallest circle's
centre, the targets on the circle include a non-obtuse triangle (Figure 3: a circle
through the vertices of an obtuse triangle can be shrunk by moving its centre toward
the vertex of the obtuse angle).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from shared.errors import RangecoverError

REL_EPS = 1e-12
"""Relative slack of the containment test ``|p - c| <= r (1 + REL_EPS)``."""

NUMPY_THRESHOLD = 2048
"""From this many points on, the containment scans run vectorised with numpy."""

_FIRST_CHUNK = 256
_MAX_CHUNK = 1 << 16
_PY_SCAN = 32
_PY_PREFIX = 4096

Point = tuple[float, float]
Points = npt.ArrayLike | Sequence[tuple[float, float]]


class GeometryError(RangecoverError, ValueError):
    """Points that no circle can be computed for: empty, badly shaped or not finite."""

    def __init__(self, what: str, rule: str) -> None:
        self.what = what
        self.rule = rule
        super().__init__(f"{what}: {rule}")


class Circle(NamedTuple):
    """A circle in the plane: centre ``(x, y)`` and radius ``r`` (metres)."""

    x: float
    y: float
    r: float

    @property
    def center(self) -> Point:
        return (self.x, self.y)

    def contains(self, point: Sequence[float], rel_eps: float = REL_EPS) -> bool:
        """Whether ``point`` is inside or on the circle, up to ``rel_eps`` of the radius."""
        return math.hypot(point[0] - self.x, point[1] - self.y) <= self.r * (1.0 + rel_eps)


def circle_from_2(a: Sequence[float], b: Sequence[float]) -> Circle:
    """The circle with segment ``ab`` as its diameter (the smallest through ``a`` and ``b``)."""
    ax, ay = float(a[0]), float(a[1])
    bx, by = float(b[0]), float(b[1])
    return _circle2(ax, ay, bx, by)


def circle_from_3(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> Circle | None:
    """The circumcircle of triangle ``abc``, or ``None`` if the three points are collinear
    up to rounding (twice the area at most ``1e-14 (|ab|² + |ac|²)``) or two of them
    (nearly) coincide (a side at most 1e-8 of the longest)."""
    return _circle3(float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(c[0]), float(c[1]))


def is_obtuse(
    a: Sequence[float], b: Sequence[float], c: Sequence[float], rel_tol: float = 1e-12
) -> bool:
    """Whether triangle ``abc`` has a strictly obtuse angle (> 90°) at some vertex.

    A right triangle is *not* obtuse: the angle at a vertex counts as obtuse only when its
    cosine is below ``-rel_tol``, so a right angle computed with rounding errors stays
    right. Three distinct collinear points have a 180° angle at the middle one and are
    obtuse. A triple with two coincident points has no defined angle there and is
    reported as not obtuse: callers that need a proper triangle should check for
    coincident points themselves.
    """
    pts = ((float(a[0]), float(a[1])), (float(b[0]), float(b[1])), (float(c[0]), float(c[1])))
    for i in range(3):
        px, py = pts[i]
        qx, qy = pts[(i + 1) % 3]
        sx, sy = pts[(i + 2) % 3]
        ux, uy = qx - px, qy - py
        vx, vy = sx - px, sy - py
        dot = ux * vx + uy * vy
        if dot < -rel_tol * math.hypot(ux, uy) * math.hypot(vx, vy):
            return True
    return False


def on_circle(points: Points, circle: Circle, tol: float | None = None) -> tuple[int, ...]:
    """Indices of the points whose distance to the circle's boundary is at most ``tol``.

    ``tol`` is in the units of the points (metres); by default it is ``1e-9 · max(r, 1)``,
    which finds the points that define an exactly computed circle.
    """
    arr = _as_points(points)
    if tol is None:
        tol = 1e-9 * max(circle.r, 1.0)
    if not (math.isfinite(tol) and tol >= 0):
        raise GeometryError("on_circle tol", f"{tol!r}: must be a finite number >= 0")
    dist = np.hypot(arr[:, 0] - circle.x, arr[:, 1] - circle.y)
    return tuple(int(i) for i in np.flatnonzero(np.abs(dist - circle.r) <= tol))


def in_polygon(vertices: Sequence[tuple[float, float]], x: float, y: float) -> bool:
    """True when (x, y) is inside the polygon or on its boundary (even-odd rule)."""
    inside = False
    n = len(vertices)
    for i in range(n):
        x1, y1 = vertices[i]
        x2, y2 = vertices[(i + 1) % n]
        if _on_segment(x1, y1, x2, y2, x, y):
            return True
        if (y1 > y) != (y2 > y):
            cross_x = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < cross_x:
                inside = not inside
    return inside


def _on_segment(x1: float, y1: float, x2: float, y2: float, x: float, y: float) -> bool:
    cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
    if abs(cross) > 1e-12 * max(1.0, abs(x2 - x1) + abs(y2 - y1)):
        return False
    return min(x1, x2) <= x <= max(x1, x2) and min(y1, y2) <= y <= max(y1, y2)


def smallest_enclosing_circle(points: Points, seed: int = 0) -> Circle:
    """The smallest circle that contains every point (Welzl's algorithm, iterative).

    ``points`` is an ``(n, 2)`` array or a sequence of ``(x, y)`` pairs, ``n >= 1``, all
    finite; duplicates and collinear points are fine. ``seed`` fixes the shuffle that
    gives the expected linear time; the circle does not depend on it beyond rounding.
    Raises :class:`GeometryError` for empty, badly shaped or non-finite input.
    """
    arr = _as_points(points)
    n = arr.shape[0]
    if n == 0:
        raise GeometryError("points", "need at least one point")
    # Column reductions on contiguous copies: much faster than reductions along axis 0.
    x0 = np.ascontiguousarray(arr[:, 0])
    y0 = np.ascontiguousarray(arr[:, 1])
    ox = (float(x0.min()) + float(x0.max())) * 0.5
    oy = (float(y0.min()) + float(y0.max())) * 0.5
    order = _permutation(seed, n)
    xs = x0[order] - ox
    ys = y0[order] - oy
    if n >= NUMPY_THRESHOLD:
        cx, cy, r = _welzl_numpy(xs, ys)
    else:
        cx, cy, r = _welzl_python(xs.tolist(), ys.tolist())
    return Circle(cx + ox, cy + oy, r)


@functools.lru_cache(maxsize=32)
def _permutation(seed: int, n: int) -> npt.NDArray[np.intp]:
    """The seeded shuffle, cached: missions ask for the circle of the same n many times."""
    order = np.random.default_rng(seed).permutation(n)
    order.flags.writeable = False
    return order


def _as_points(points: Points) -> npt.NDArray[np.float64]:
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeometryError("points", f"must be numbers shaped (n, 2): {exc}") from None
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GeometryError("points", f"must be shaped (n, 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise GeometryError(f"points[{bad}]", f"{arr[bad].tolist()} is not finite")
    return arr


def _circle2(ax: float, ay: float, bx: float, by: float) -> Circle:
    cx = (ax + bx) * 0.5
    cy = (ay + by) * 0.5
    r = max(math.hypot(ax - cx, ay - cy), math.hypot(bx - cx, by - cy))
    return Circle(cx, cy, r)


def _circle3(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> Circle | None:
    # Work relative to a so that the determinant is computed on differences.
    ebx = bx - ax
    eby = by - ay
    epx = px - ax
    epy = py - ay
    d = 2.0 * (ebx * epy - eby * epx)
    b2 = ebx * ebx + eby * eby
    p2 = epx * epx + epy * epy
    # Collinear when the doubled area is tiny against the side lengths; and two points
    # (nearly) coincident when one side is below 1e-8 of the longest: the direction
    # between them, and so the centre, is then known only to ~eps / 1e-8 (a point 1e-12
    # from another put the three 2e-5 × r off the circle).
    bp2 = (px - bx) ** 2 + (py - by) ** 2
    if abs(d) <= 1e-14 * (b2 + p2) or min(b2, p2, bp2) <= 1e-16 * max(b2, p2, bp2):
        return None
    cx = ax + (epy * b2 - eby * p2) / d
    cy = ay + (ebx * p2 - epx * b2) / d
    # The radius from the rounded centre, so that the three points are surely inside.
    r = max(
        math.hypot(ax - cx, ay - cy),
        math.hypot(bx - cx, by - cy),
        math.hypot(px - cx, py - cy),
    )
    return Circle(cx, cy, r)


def _circle3_safe(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> Circle:
    """The circle through three boundary points, or on the farthest pair when collinear."""
    c = _circle3(ax, ay, bx, by, px, py)
    if c is not None:
        return c
    best = max(
        (_circle2(ax, ay, bx, by), _circle2(ax, ay, px, py), _circle2(bx, by, px, py)),
        key=lambda k: k.r,
    )
    return best


def _welzl_python(xs: list[float], ys: list[float]) -> tuple[float, float, float]:
    """Welzl's loop on Python floats (fastest for small inputs)."""
    n = len(xs)
    k1 = 1.0 + REL_EPS
    cx, cy, r = xs[0], ys[0], 0.0
    lim = 0.0
    for i in range(1, n):
        px = xs[i]
        py = ys[i]
        dx = px - cx
        dy = py - cy
        if dx * dx + dy * dy <= lim:
            continue
        # p_i is on the boundary of the circle of points 0..i.
        cx, cy, r = px, py, 0.0
        lim = 0.0
        for j in range(i):
            qx = xs[j]
            qy = ys[j]
            dx = qx - cx
            dy = qy - cy
            if dx * dx + dy * dy <= lim:
                continue
            # p_i and p_j are on the boundary of the circle of points 0..j and p_i.
            cx, cy, r = _circle2(px, py, qx, qy)
            t = r * k1
            lim = t * t
            for k in range(j):
                sx = xs[k]
                sy = ys[k]
                dx = sx - cx
                dy = sy - cy
                if dx * dx + dy * dy <= lim:
                    continue
                cx, cy, r = _circle3_safe(px, py, qx, qy, sx, sy)
                t = r * k1
                lim = t * t
    return cx, cy, r


class _Scanner:
    """Finds the first point outside a circle in an index range of the shuffled points.

    Long ranges are scanned with numpy in chunks that grow, so that an early violator
    costs little; short ranges at the front (where the inner loops of Welzl's algorithm
    spend most of their calls) are scanned on Python floats, which beats numpy's
    per-call overhead there.
    """

    def __init__(self, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]) -> None:
        self.xs = xs
        self.ys = ys
        self.xl: list[float] = xs[:_PY_PREFIX].tolist()
        self.yl: list[float] = ys[:_PY_PREFIX].tolist()

    def first_outside(self, start: int, stop: int, cx: float, cy: float, lim: float) -> int:
        """The first index in ``[start, stop)`` with squared distance to ``(cx, cy)`` above
        ``lim``, or ``stop`` if there is none."""
        if stop - start <= _PY_SCAN and stop <= _PY_PREFIX:
            xl = self.xl
            yl = self.yl
            for k in range(start, stop):
                dx = xl[k] - cx
                dy = yl[k] - cy
                if dx * dx + dy * dy > lim:
                    return k
            return stop
        xs = self.xs
        ys = self.ys
        chunk = _FIRST_CHUNK
        a = start
        while a < stop:
            b = min(stop, a + chunk)
            ex = xs[a:b] - cx
            ey = ys[a:b] - cy
            out = ex * ex + ey * ey > lim
            hit = int(out.argmax())
            if out[hit]:
                return a + hit
            a = b
            if chunk < _MAX_CHUNK:
                chunk <<= 1
        return stop


def _welzl_numpy(
    xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
) -> tuple[float, float, float]:
    """Welzl's loop with vectorised containment scans (fastest for large inputs)."""
    n = xs.shape[0]
    k1 = 1.0 + REL_EPS
    scan = _Scanner(xs, ys).first_outside
    cx, cy, r = float(xs[0]), float(ys[0]), 0.0
    i = scan(1, n, cx, cy, 0.0)
    while i < n:
        px, py = float(xs[i]), float(ys[i])
        cx, cy, r = px, py, 0.0
        lim = 0.0
        j = scan(0, i, cx, cy, lim)
        while j < i:
            qx, qy = float(xs[j]), float(ys[j])
            cx, cy, r = _circle2(px, py, qx, qy)
            t = r * k1
            lim = t * t
            k = scan(0, j, cx, cy, lim)
            while k < j:
                cx, cy, r = _circle3_safe(px, py, qx, qy, float(xs[k]), float(ys[k]))
                t = r * k1
                lim = t * t
                k = scan(k + 1, j, cx, cy, lim)
            j = scan(j + 1, i, cx, cy, lim)
        t = r * k1
        i = scan(i + 1, n, cx, cy, t * t)
    return cx, cy, r
