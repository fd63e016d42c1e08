"""What the pursuit strategy hands on about its estimates: the smallest circle kept warm
between steps, the estimates as a mapping, and each beacon's stated uncertainty."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

import numpy as np

from drone.strategies.base import Belief
from drone.tracking import Snapshot
from shared.geometry import REL_EPS, Circle, Point, smallest_enclosing_circle


class WarmCircle:
    """The smallest enclosing circle of a point set that changes a little per call.

    Warm start: the circle of last call's boundary points (two or three), recomputed at
    their new places, is tested against every point (one vectorised pass); the circle
    of a subset that contains every point *is* the smallest circle of all of them (no
    smaller circle can contain the subset), so the answer is Welzl's, exact up to
    rounding. Points found outside join the subset (the worst first) and the test
    repeats; after a few rounds without success, plain Welzl on all points.
    """

    _ROUNDS = 4

    def __init__(self) -> None:
        self._support: np.ndarray | None = None

    def __call__(self, points: np.ndarray) -> Circle:
        n = len(points)
        circle: Circle | None = None
        gap: np.ndarray | None = None
        support = self._support
        if support is not None and len(support) and int(support.max()) < n:
            for _ in range(self._ROUNDS):
                c = smallest_enclosing_circle(points[support])
                gap = np.hypot(points[:, 0] - c.x, points[:, 1] - c.y)
                out = np.flatnonzero(gap > c.r * (1.0 + REL_EPS))
                if not len(out):
                    circle = c
                    break
                worst = out[np.argsort(-gap[out])[:4]]
                support = np.union1d(support, worst)
        if circle is None:
            circle = smallest_enclosing_circle(points)
            gap = None
        if gap is None:
            gap = np.hypot(points[:, 0] - circle.x, points[:, 1] - circle.y)
        # the boundary points, as shared.geometry.on_circle finds them
        self._support = np.flatnonzero(np.abs(gap - circle.r) <= 1e-9 * max(circle.r, 1.0))
        return circle


class PointMap(Mapping[str, Point | None]):
    """The estimates a plan used, by beacon, read from the points array on demand."""

    def __init__(self, snap: Snapshot, points: np.ndarray) -> None:
        self._ids, self._index, self._points = snap.ids, snap.index, points

    def __getitem__(self, beacon: str) -> Point | None:
        i = self._index[beacon]
        x, y = float(self._points[i, 0]), float(self._points[i, 1])
        return (x, y) if math.isfinite(x) and math.isfinite(y) else None

    def __iter__(self) -> Iterator[str]:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)


class BeliefMap(Mapping[str, Belief]):
    """Each beacon's covariance and p_t offset, where the tracker has them, built on
    demand from the snapshot's arrays (a step that nobody publishes does not pay for
    one object per beacon)."""

    def __init__(self, snap: Snapshot) -> None:
        self._snap = snap
        finite = np.isfinite(snap.cov).all(axis=(1, 2))
        self._ids = tuple(b for b, ok in zip(snap.ids, finite, strict=True) if ok)

    def __getitem__(self, beacon: str) -> Belief:
        i = self._snap.index[beacon]
        c = self._snap.cov[i]
        if not np.isfinite(c).all():
            raise KeyError(beacon)
        b, sd = float(self._snap.offsets[i, 0]), float(self._snap.offsets[i, 1])
        known = math.isfinite(b) and math.isfinite(sd)
        return Belief(
            covariance=(float(c[0, 0]), float(0.5 * (c[0, 1] + c[1, 0])), float(c[1, 1])),
            tx_offset_db=b if known else None,
            tx_offset_sd_db=sd if known else None,
        )

    def __iter__(self) -> Iterator[str]:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)
