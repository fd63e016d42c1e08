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

import numpy as np
from scipy.special import ndtr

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
    if not np.isfinite(z).all():
        return None
    return float(np.prod(ndtr(z)))
