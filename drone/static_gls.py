"""The algebra of the static fit (:mod:`drone.static_fit`): residuals and Jacobians of a
beacon's readings under θ = (sₓ, s_y, b, e), and the least-squares sums the fit is made
of — per segment of the path when a correlated field ties the readings of one place
together, per reading when the readings are independent. Pure: arrays in, arrays out.
"""

from __future__ import annotations

import math

import numpy as np

from drone.kernels import static_distances, static_sums
from shared.radio import RadioModel

_LN10 = math.log(10.0)

Sums = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Per beacon: the data's χ² (k,), normal matrix (k, 4, 4) and gradient side (k, 4)."""


def _columns(
    model: RadioModel, theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
    p: np.ndarray,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:  # fmt: skip
    """The readings' residuals (k, H) at ``theta`` (k, 4) and their Jacobian's columns of
    sₓ, s_y and e, (k, H) each (that of b is 1)."""
    eps = model.path_loss_exponent + theta[:, 3:4]
    dx, dy = x - theta[:, 0:1], y - theta[:, 1:2]
    rho = np.maximum(dx * dx + dy * dy + z * z, 1e-6)
    log_rho = np.log10(rho)
    e = p - (model.tx_power_dbm + theta[:, 2:3] - 5.0 * eps * log_rho)
    g = 10.0 * eps / (_LN10 * rho)
    return e, (g * dx, g * dy, -5.0 * log_rho)


def residuals(
    model: RadioModel, theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
    p: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The readings' residuals (k, H) at ``theta`` (k, 4) and their Jacobians (k, H, 4)."""
    e, (jx, jy, je) = _columns(model, theta, x, y, z, p)
    return e, np.stack([jx, jy, np.ones_like(jx), je], axis=2)


def segment_means(
    e: np.ndarray, jac: np.ndarray, w: np.ndarray, seg: np.ndarray, segs: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per beacon: the segments' reading counts n (k, S), mean residuals ē (k, S) and mean
    Jacobians J̄ (k, S, 4) of readings weighted ``w`` in segments ``seg`` (k, H)."""
    k = len(e)
    segs = max(segs, 1)
    key = (np.arange(k)[:, None] * segs + seg.astype(np.int64)).ravel()
    size = k * segs
    n = np.bincount(key, w.ravel(), size).reshape(k, segs)
    safe = np.maximum(n, 1e-300)
    mean_e = np.bincount(key, (w * e).ravel(), size).reshape(k, segs) / safe
    mean_j = np.stack(
        [np.bincount(key, (w * jac[:, :, i]).ravel(), size).reshape(k, segs) / safe
         for i in range(4)],
        axis=2,
    )  # fmt: skip
    return n, mean_e, mean_j


def within_segments(
    e: np.ndarray, jac: np.ndarray, w: np.ndarray, n: np.ndarray, mean_e: np.ndarray,
    mean_j: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The within-segment normal matrix (k, 4, 4), gradient side (k, 4) and sum of
    squares (k,): the deviations of readings from their segment's mean
    (:func:`segment_means`), which the field (one value per segment) does not touch."""
    wj = w[:, :, None] * jac
    nj = n[:, :, None] * mean_j
    a_in = wj.transpose(0, 2, 1) @ jac - nj.transpose(0, 2, 1) @ mean_j
    b_in = (wj.transpose(0, 2, 1) @ e[:, :, None])[:, :, 0] - (
        nj.transpose(0, 2, 1) @ mean_e[:, :, None]
    )[:, :, 0]
    sq_in = (w * e * e).sum(axis=1) - (n * mean_e * mean_e).sum(axis=1)
    return a_in, b_in, sq_in


def segment_gls(mean_e: np.ndarray, mean_j: np.ndarray, cinv: np.ndarray) -> Sums:
    """Generalised least squares on the segment means, whose covariance's inverse is
    ``cinv`` (k, S, S)."""
    cj = cinv @ mean_j
    a = mean_j.transpose(0, 2, 1) @ cj
    b = (cj.transpose(0, 2, 1) @ mean_e[:, :, None])[:, :, 0]
    return np.einsum("ks,kst,kt->k", mean_e, cinv, mean_e), a, b


def reading_wls(
    model: RadioModel, theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
    p: np.ndarray, w: np.ndarray, var: float,
) -> Sums:  # fmt: skip
    """Weighted least squares on independent readings of variance ``var``/w at ``theta``:
    what the segment GLS plus the within-segment part come to when the covariance of the
    segment means is diagonal (σ²/n), without the segment sums (one compiled pass over
    the readings, :func:`drone.kernels.static_sums`)."""
    rho = static_distances(theta, x, y, z)
    return static_sums(
        theta, x, y, p, w, rho, np.log10(rho), 1.0 / var, model.tx_power_dbm,
        model.path_loss_exponent,
    )  # fmt: skip
