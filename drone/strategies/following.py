"""What the camera must hold while it follows a moving group: each fix's reach along
the line from the drone, and the static fixes that stand in for targets of a group that
walked on, carried forward with the group."""

from __future__ import annotations

import numpy as np

from drone.strategies.base import Point
from drone.strategies.coverage import K95, region_radius
from drone.tracking import Snapshot


def radial_reach(
    points: np.ndarray, cov: np.ndarray, here: Point, sigmas: float, extra_var: np.ndarray
) -> np.ndarray:
    """Per fix, its distance from ``here`` plus ``sigmas`` standard deviations of its
    covariance along the line from ``here`` (its largest one right below), with
    ``extra_var`` added: every fitted target, trusted or not. NaN without a fit."""
    rel = points - np.asarray(here)
    distance = np.hypot(rel[:, 0], rel[:, 1])
    u = rel / np.maximum(distance, 1e-9)[:, None]
    radial = np.einsum("ki,kij,kj->k", u, cov, u)
    lam = (region_radius(cov) / K95) ** 2
    var = np.where(distance > 1e-6, radial, lam) + extra_var
    fitted = np.isfinite(var) & np.isfinite(distance)
    return np.where(fitted, distance + sigmas * np.sqrt(np.maximum(var, 0.0)), np.nan)


def stand_ins(snap: Snapshot) -> np.ndarray:
    """(m,) the rows of a moving group that a static fit stands in for (the tracker's
    handover after the group walked on): a position with a velocity of exactly zero."""
    return np.isfinite(snap.positions).all(axis=1) & (snap.velocities == 0.0).all(axis=1)


def walked_on(
    snap: Snapshot, age_s: float, floor_mps: float, prior_mps: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per row, how far a static fix standing in for a target that walks on has moved
    in the ``age_s`` since the group walked on, and the variance that adds (zero for
    the others): the group's velocity (the median of its trusted moving fits) and the
    scatter of their velocities (at least ``floor_mps``; ``prior_mps``, the walk
    model's prior, while none is trusted), times ``age_s``."""
    stale = stand_ins(snap)
    k = len(stale)
    if not stale.any():
        return np.zeros((k, 2)), np.zeros(k)
    movers = snap.trusted & ~stale
    if movers.any():
        v = snap.velocities[movers]
        centre = np.median(v, axis=0)
        scatter2 = float(np.mean(np.sum((v - centre) ** 2, axis=1))) / 2.0
        scatter2 = max(scatter2, floor_mps**2)
    else:
        centre = np.zeros(2)
        scatter2 = prior_mps**2
    shift = np.where(stale[:, None], centre * age_s, 0.0)
    return shift, np.where(stale, scatter2 * age_s * age_s, 0.0)
