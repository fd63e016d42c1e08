"""Honest coverage: what the camera must hold, from the drone's own uncertainty.

The footprint is a disc of radius z·tan(φ/2) centred under the drone. A target the
tracker has placed at μ with covariance Σ lies, with 95 % probability, in the ellipse
(s − μ)ᵀ Σ⁻¹ (s − μ) ≤ χ²₂(0.95) = 5.991; the farthest point of that ellipse from the
drone at p is at most |μ − p| + k·√λ_max(Σ), k = √5.991 = 2.448 (the *reach* of the
target). A target not yet placed is anywhere at its range from the drone: its reach is
that range times the factor its log-range may be off by (the radio's shadowing and the
transmitter offsets the tracker allows, at k standard deviations). A target whose data
leave a second basin open (a mirror image across a straight leg) reaches as far as the
same region about either place.

The footprint covers the drone's 95 % regions of every target when its radius is at
least the largest reach; :func:`confidence` is the probability, under the same
Gaussians, that every target is in a footprint of a given radius: the product over
targets of Φ((R − |μ − p|) / σ_r), σ_r the standard deviation along the line from the
drone (the tangential spread moves a target off the disc only to second order).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize
from scipy.special import log_ndtr, ndtr

K95 = math.sqrt(-2.0 * math.log(0.05))
"""√χ²₂(0.95) = 2.448: the 95 % ellipse of a 2D Gaussian, in standard deviations."""


def region_radius(cov: np.ndarray) -> np.ndarray:
    """K95·√λ_max(Σ) per target: the largest half-axis of its 95 % ellipse."""
    with np.errstate(invalid="ignore"):
        trace = cov[:, 0, 0] + cov[:, 1, 1]
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
        lam_max = 0.5 * trace + np.sqrt(np.maximum(0.25 * trace * trace - det, 0.0))
    return K95 * np.sqrt(np.maximum(lam_max, 0.0))


def reach(
    points: np.ndarray,
    cov: np.ndarray,
    placed: np.ndarray,
    here: tuple[float, float],
    ranges: np.ndarray,
    range_factor: float,
    rivals: np.ndarray | None = None,
) -> np.ndarray:
    """Per target, the distance from ``here`` to the far side of its 95 % region (and
    of the same region about its rival basin, where one is not ruled out)."""
    here_a = np.asarray(here)
    rel = points - here_a
    distance = np.hypot(rel[:, 0], rel[:, 1])
    radius = region_radius(cov)
    placed_reach = distance + radius
    if rivals is not None:
        other = np.hypot(rivals[:, 0] - here_a[0], rivals[:, 1] - here_a[1]) + radius
        placed_reach = np.where(np.isfinite(other), np.maximum(placed_reach, other), placed_reach)
    unplaced = np.nan_to_num(ranges, nan=0.0) * range_factor
    ok = placed & np.isfinite(placed_reach)
    return np.where(ok, placed_reach, np.maximum(unplaced, distance))


def confidence(
    points: np.ndarray,
    cov: np.ndarray,
    placed: np.ndarray,
    here: tuple[float, float],
    radius: float,
    rivals: np.ndarray | None = None,
) -> float | None:
    """P(every target in the disc of ``radius`` about ``here``), or None while a target
    is not placed. A target with an open rival basin counts at the worse of the two
    places (the data do not say which it is)."""
    z = _margins(points, cov, placed, here, radius, rivals)
    return None if z is None else float(np.prod(ndtr(z)))


_SEARCH = {"xatol": 0.01, "fatol": 1e-6, "maxfev": 400}
"""Nelder–Mead to a centimetre (the drone's own position tolerance is coarser)."""


def best_view(
    points: np.ndarray,
    cov: np.ndarray,
    placed: np.ndarray,
    radius: float,
    starts: Sequence[tuple[float, float]],
    rivals: np.ndarray | None = None,
) -> tuple[float, float] | None:
    """The place whose disc of ``radius`` holds every target with the highest
    :func:`confidence` (None while a target is not placed): a local search (Nelder–Mead
    on its logarithm, which stays finite where the probability underflows) from each of
    ``starts``, the best end kept — never worse than the best start."""

    def cost(c: np.ndarray) -> float:
        z = _margins(points, cov, placed, (float(c[0]), float(c[1])), radius, rivals)
        return math.inf if z is None else -float(np.sum(log_ndtr(z)))

    best: tuple[float, np.ndarray] | None = None
    for start in starts:
        x0 = np.asarray(start, dtype=float)
        at_start = cost(x0)
        if not math.isfinite(at_start):
            continue
        found = minimize(cost, x0, method="Nelder-Mead", options=_SEARCH)
        for value, x in ((float(found.fun), found.x), (at_start, x0)):
            if best is None or value < best[0]:
                best = (value, x)
    return None if best is None else (float(best[1][0]), float(best[1][1]))


class BestView:
    """:func:`best_view` of a settled group, searched again at most every ``every_s``
    (its estimates change slowly; one search costs a few milliseconds) from the place
    found last, the group's centre and the drone."""

    def __init__(self, every_s: float = 1.0) -> None:
        self.every_s = every_s
        self._at: tuple[float, float] | None = None
        self._t = -math.inf

    def reset(self) -> None:
        self._at, self._t = None, -math.inf

    def __call__(
        self,
        t_s: float,
        points: np.ndarray,
        cov: np.ndarray,
        placed: np.ndarray,
        radius: float,
        rivals: np.ndarray | None,
        center: tuple[float, float],
        here: tuple[float, float],
    ) -> tuple[float, float]:
        """Where to hold (the centre while a target is not placed)."""
        if self._at is None or t_s - self._t >= self.every_s - 1e-9:
            starts = [center, here] + ([self._at] if self._at is not None else [])
            self._at = best_view(points, cov, placed, radius, starts, rivals) or center
            self._t = t_s
        return self._at


def _margins(
    points: np.ndarray,
    cov: np.ndarray,
    placed: np.ndarray,
    here: tuple[float, float],
    radius: float,
    rivals: np.ndarray | None,
) -> np.ndarray | None:
    """Per target, (radius − distance) in standard deviations along the line from
    ``here`` (None: a target not placed, or a margin not finite)."""
    if not len(points) or not placed.all():
        return None
    if rivals is not None:
        here_a = np.asarray(here)
        far = np.hypot(*(rivals - here_a).T) > np.hypot(*(points - here_a).T)
        points = np.where((np.isfinite(rivals).all(axis=1) & far)[:, None], rivals, points)
    rel = points - np.asarray(here)
    distance = np.hypot(rel[:, 0], rel[:, 1])
    u = rel / np.maximum(distance, 1e-12)[:, None]
    var = np.einsum("ki,kij,kj->k", u, cov, u)
    sd = np.sqrt(np.maximum(var, 1e-18))
    z = (radius - distance) / sd
    return z if np.isfinite(z).all() else None
