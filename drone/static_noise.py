"""The static fit's noise model and offsets' prior, learned from the group (pure).

Used by :mod:`drone.static_fit`: the shadowing field's variance σ_u² and correlation
length L by the restricted likelihood of the trusted fits' segment residuals over a
grid, and the p_t / ε offsets' prior from the spread of the fits' own offsets
(empirical Bayes).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from drone.static_fit_config import StaticFitConfig

UNSEEN = 1e12
"""Variance given to a segment in which a beacon has no reading (it then weighs 0)."""
SHARES = (0.0625, 0.125, 0.25, 0.5, 0.75, 1.0, 1.5)
"""σ_u² tried, as shares of the residuals' mean square."""


def reml(
    kern: np.ndarray,
    n: np.ndarray,
    e: np.ndarray,
    jac: np.ndarray,
    fixed: np.ndarray,
    var_nu: float,
) -> float:
    """−2 restricted log-likelihood of the segment residuals ``e`` (counts ``n``, mean
    Jacobians ``jac``; ``kern`` the field's covariance between the segments; ``fixed``,
    the information that does not depend on the field): the fits' own parameters absorb
    some of the field, and the term log det(JᵀC⁻¹J) puts that back, or σ_u² would come
    out too small."""
    diag = np.where(n > 0, var_nu / np.maximum(n, 1e-300), UNSEEN)
    c = kern[None, :, :] + diag[:, :, None] * np.eye(len(kern))[None]
    cinv = np.linalg.inv(c)
    logdet = np.linalg.slogdet(c)[1] - (n <= 0).sum(axis=1) * math.log(UNSEEN)
    quad = np.einsum("ks,kst,kt->k", e, cinv, e)
    info = jac.transpose(0, 2, 1) @ cinv @ jac + fixed
    return float((logdet + quad + np.linalg.slogdet(info)[1]).sum())


def _least_on_grid(
    cost: Callable[[float, float], float], mean_sq: float, lengths: Sequence[float]
) -> tuple[float, float, float]:
    """(cost, σ_u², L) of the least ``cost(σ_u², L)`` over the grid."""
    best = (math.inf, 0.0, lengths[0])
    for length in lengths:
        for share in SHARES:
            value = cost(share * mean_sq, length)
            if value < best[0]:
                best = (value, share * mean_sq, length)
    return best


def field_on_grid(
    cost: Callable[[float, float, bool], float],
    mean_sq: float,
    lengths: Sequence[float],
    length_now: float,
    told: float,
    evidence: float,
    drift_bias: float,
) -> tuple[float, float, bool, float]:
    """(σ_u², L, along the path, margin) of the least ``cost(σ_u², L, along_path)`` over
    the grid; (0, ``length_now``, False, 0) — the readings independent — unless a
    correlation beats independence by ``evidence``; a correlation found has σ_u² at least
    ``told``. The margin is how much better the kernel by travel explains the residuals
    than the kernel by place (−2 log-likelihood); they are a drift along the path (what a
    group that walks on makes of a static fit's residuals), not a field of the place,
    when it exceeds −``drift_bias``. Measured: on the field preset the place kernel wins
    by 1–5 after one lap and by 20–60 after several (fig5_field, seeds 1–3); a group
    walking on after a stop at 2 dB is read better by travel, by 38 and 61 at 16 and 31 s
    into the walk (stop_and_go, noise seed 6)."""
    iid = cost(0.0, length_now, False)
    place = _least_on_grid(lambda v, L: cost(v, L, False), mean_sq, lengths)
    if iid - place[0] < evidence:
        # No clear evidence of a field: the readings are independent (the paper).
        return 0.0, length_now, False, 0.0
    drift = _least_on_grid(lambda v, L: cost(v, L, True), mean_sq, lengths)
    margin = place[0] - drift[0]
    along = margin > -drift_bias
    best = drift if along else place
    # Correlated: the told σ is the shadowing's (eq. 4's ν), and the fits absorb part
    # of a field, so the likelihood's σ_u² errs low; never below the told.
    return max(best[1], told), best[2], along, margin


def population_prior(
    values: np.ndarray, own_var: np.ndarray, wide: float, floor: float, inflation: float
) -> float:
    """The precision of one offset's prior from the group: the robust spread (1.4826
    MAD: a fit in a wrong basin does not widen it) of the fits' ``values`` less their
    median own variance, times ``inflation``, plus ``floor``²; never wider than
    ``wide`` (a precision)."""
    mad = 1.4826 * float(np.median(np.abs(values - np.median(values))))
    var = inflation * max(mad * mad - float(np.median(own_var)), 0.0) + floor**2
    return max(1.0 / var, wide)


def group_offset_priors(
    theta: np.ndarray, cov: np.ndarray, sure: np.ndarray, config: StaticFitConfig
) -> np.ndarray:
    """(2,) the precisions of the p_t and ε offsets' priors from the group (empirical
    Bayes) — ``theta`` (k, 4) and ``cov`` (k, 4, 4) the fits, ``sure`` (k,) those fitted
    beyond their rivals' margin: the beacons' offsets are draws of one population, so the
    spread of the fits' offsets less their own variance (times ``group_inflation``, plus
    a floor) is the prior of each, never wider than the configured one. A radio whose
    transmitters agree (the paper's) learns that they do, and the offsets stop costing
    geometry; one whose transmitters differ keeps a wide prior."""
    cfg = config
    wide = np.array([1.0 / cfg.offset_prior_db**2, 1.0 / cfg.exponent_prior**2])
    # Only fits that have learned their own offset (its spread well inside the wide
    # prior) tell the population's spread; a poor fit's offset is mostly prior.
    informed = (cov[:, 2, 2] < 0.25 / wide[0]) & (cov[:, 3, 3] < 0.25 / wide[1])
    good = sure & informed
    if np.count_nonzero(good) < cfg.group_min:
        return wide
    theta, cov = theta[good], cov[good]
    return np.array(
        [
            population_prior(theta[:, i], cov[:, i, i], wide[i - 2], floor, cfg.group_inflation)
            for i, floor in ((2, cfg.offset_floor_db), (3, cfg.exponent_floor))
        ]
    )
