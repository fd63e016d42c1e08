"""Target positions from the range history and the drone's own positions.

Linear least squares: for a static target s seen at range d from the drone at p,

    |p − s|² = d²   ⇔   −2 pₓ sₓ − 2 p_y s_y + |s|² = d² − |p|²,

which is linear in (sₓ, s_y, |s|²). The row a = (−2pₓ, −2p_y, 1) depends only on the
drone's position, so the 3×3 normal matrix M = Σ a aᵀ is accumulated once per step and
serves every target; each target only adds its right-hand side Σ a (d² − |p|²). A target
heard from step n₀ on uses M − M(n₀) (plus the rows of any steps it missed subtracted).

Bad geometry: from a straight path the two mirror images of a target explain the ranges
equally well and M is singular. M holds the moments of the drone's positions, so the
spread of the path across its main direction (√ of the smaller eigenvalue of their
covariance) is read from it; below ``min_spread_m`` no estimate is reported.

Optional refinement: a filterpy ExtendedKalmanFilter per target (state [sₓ, s_y], static,
measurement d = |p − s|), started from the least-squares fix once the geometry is good.
``python -m bench localization`` measures both (error and time per fix).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from drone.ranging import Range
from drone.vehicle import Pose
from shared.geometry import Point

if TYPE_CHECKING:  # filterpy (scipy.stats) is 47 MB resident: imported where refined
    from filterpy.kalman import ExtendedKalmanFilter


@dataclass(frozen=True)
class LocalizerConfig:
    min_spread_m: float = 0.3
    """Least spread of the drone's path across its main direction before estimating."""
    refine: bool = False
    """Refine each least-squares fix with an EKF (see the module docstring)."""
    ekf_process_var: float = 1e-6
    """EKF process noise per step (m²), a little, so the filter never freezes."""


class _Target:
    __slots__ = ("ekf", "missed", "rhs", "start")

    def __init__(self, start: np.ndarray) -> None:
        self.start = start.copy()
        self.missed = np.zeros((3, 3))
        self.rhs = np.zeros(3)
        self.ekf: ExtendedKalmanFilter | None = None


def _hx(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.array([math.hypot(x[0] - p[0], x[1] - p[1])])


def _jacobian(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    dx, dy = x[0] - p[0], x[1] - p[1]
    r = max(math.hypot(dx, dy), 1e-6)
    return np.array([[dx / r, dy / r]])


class Localizer:
    """Least-squares (optionally EKF-refined) position estimates of every beacon."""

    def __init__(self, config: LocalizerConfig | None = None) -> None:
        self.config = config or LocalizerConfig()
        self._normal = np.zeros((3, 3))
        self._targets: dict[str, _Target] = {}
        self._cache: dict[str, Point | None] = {}

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> None:
        """Raw readings are not used: this localizer learns from the filtered ranges."""

    def add(self, pose: Pose, ranges: Mapping[str, Range], t_s: float = 0.0) -> None:
        """One step: the drone at ``pose`` measured ``ranges`` (static targets: the
        time ``t_s`` does not matter)."""
        px, py = pose.x, pose.y
        row = np.array([-2.0 * px, -2.0 * py, 1.0])
        outer = np.outer(row, row)
        base = px * px + py * py
        for beacon in self._targets.keys() - ranges.keys():
            self._targets[beacon].missed += outer
        for beacon, rng in ranges.items():
            target = self._targets.get(beacon)
            if target is None:
                target = self._targets[beacon] = _Target(self._normal)
            target.rhs += row * (rng.d * rng.d - base)
        self._normal += outer
        self._cache.clear()
        if self.config.refine:
            self._refine(np.array([px, py]), ranges)

    def _refine(self, p: np.ndarray, ranges: Mapping[str, Range]) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        for beacon, rng in ranges.items():
            target = self._targets[beacon]
            if target.ekf is None:
                fix = self._solve(target)
                if fix is None:
                    continue
                ekf = ExtendedKalmanFilter(dim_x=2, dim_z=1)
                ekf.x = np.array(fix)
                ekf.P = np.eye(2)
                ekf.Q = np.eye(2) * self.config.ekf_process_var
                target.ekf = ekf
            ekf = target.ekf
            ekf.predict()
            ekf.update(np.array([rng.d]), _jacobian, _hx, R=max(rng.var, 1e-6), args=p, hx_args=p)

    def forget(self, beacon: str) -> None:
        self._targets.pop(beacon, None)
        self._cache.pop(beacon, None)

    def spread_m(self, beacon: str) -> float:
        """How far the path seen by ``beacon`` strays across its main direction (m)."""
        target = self._targets.get(beacon)
        return 0.0 if target is None else _spread(self._matrix(target))

    def _matrix(self, target: _Target) -> np.ndarray:
        result: np.ndarray = self._normal - target.start - target.missed
        return result

    def _solve(self, target: _Target) -> Point | None:
        m = self._matrix(target)
        if _spread(m) < self.config.min_spread_m:
            return None
        try:
            s = np.linalg.solve(m, target.rhs)
        except np.linalg.LinAlgError:
            return None
        if not (math.isfinite(s[0]) and math.isfinite(s[1])):
            return None
        return (float(s[0]), float(s[1]))

    def estimate(self, beacon: str) -> Point | None:
        """The position of ``beacon``, or None while the geometry cannot tell."""
        if beacon in self._cache:
            return self._cache[beacon]
        target = self._targets.get(beacon)
        result: Point | None = None
        if target is not None:
            if target.ekf is not None:
                result = (float(target.ekf.x[0]), float(target.ekf.x[1]))
            else:
                result = self._solve(target)
        self._cache[beacon] = result
        return result

    def estimates(self, beacons: Iterable[str]) -> dict[str, Point | None]:
        return {b: self.estimate(b) for b in beacons}


def _spread(m: np.ndarray) -> float:
    """√(smaller eigenvalue of the covariance of the positions behind normal matrix m)."""
    n = m[2, 2]
    if n < 3.0:
        return 0.0
    mx, my = -m[0, 2] / (2.0 * n), -m[1, 2] / (2.0 * n)
    cxx = m[0, 0] / (4.0 * n) - mx * mx
    cyy = m[1, 1] / (4.0 * n) - my * my
    cxy = m[0, 1] / (4.0 * n) - mx * my
    half_trace = 0.5 * (cxx + cyy)
    gap = math.hypot(0.5 * (cxx - cyy), cxy)
    smallest = half_trace - gap
    return math.sqrt(smallest) if smallest > 0.0 else 0.0
