"""The Cramér–Rao bound of a target's position for the readings a path collected (pure).

The model of one reading taken at the drone's position xᵢ (3D) of a beacon at s (2D):
h = p_t + b − 10 (ε + e) log10 Dᵢ, Dᵢ = |xᵢ − (s, 0)|, with unknowns θ = (sₓ, s_y, b, e):
the position, the offset of the beacon's p_t from the nominal one and of its ε. The
noise of the readings is Gaussian with covariance

    Cᵢⱼ = σ² exp(−|xᵢ − xⱼ| / L)  +  δᵢⱼ (var_fading + q²/12) / nᵢ

— the correlated shadowing (Gudmundson, over the drone's 3D positions, as
:class:`shared.channel.ShadowingField` draws it; i.i.d. when L = 0), and per reading
the Rician fading in dB (:func:`rician_db_variance`, computed numerically) and the
quantisation step q. The priors are the channel's: b ~ U(±a) (variance a²/3),
e ~ U(±w) (w²/3); a parameter whose spread is 0 is known and left out.
Fisher information F = Jᵀ C⁻¹ J (+ the priors' precision), the bound on the position
error sqrt(trace of the position block of F⁻¹), with J evaluated at the true θ.

To keep it cheap the readings are binned along the (3D) path: every bin of
:data:`BIN_M` of path holds the mean of its readings (nᵢ of them) at their mean
position; the shadowing is the same within a bin (L ≫ 0.25 m), the per-reading noise
averages down by nᵢ.

:func:`footprint_bound` turns the bounds of a group into the footprint that would hold
every target's 95 % region for an estimator at the bound (what the readings of the path
allow the honest-coverage rule).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np
from scipy import integrate, optimize, stats

from drone.strategies.coverage import K95
from shared.geometry import smallest_enclosing_circle

BIN_M = 0.25
"""Path length per bin of readings (m)."""
_LOG10 = math.log(10.0)


@functools.cache
def rician_db_variance(k_db: float) -> float:
    """Variance (dB²) of 10·log10 |h|², h = √(K/(K+1)) + CN(0, 1/(K+1)); 0 without fading."""
    if math.isinf(k_db):
        return 0.0
    k = 10.0 ** (k_db / 10.0)
    # 2(K+1)|h|² is noncentral χ² with 2 degrees of freedom and non-centrality 2K.
    law = stats.ncx2(2, 2.0 * k)
    scale = 10.0 / _LOG10

    def moment(power: int) -> float:
        value, _ = integrate.quad(
            lambda u: (scale * u) ** power * law.pdf(math.exp(u)) * math.exp(u),
            -60.0,
            math.log(law.ppf(1.0 - 1e-12)),
            limit=400,
        )
        return float(value)

    mean = moment(1)
    return moment(2) - mean * mean


def bin_path(
    positions: np.ndarray, rssi: np.ndarray, bin_m: float = BIN_M
) -> tuple[np.ndarray, ...]:
    """Readings ((k, 3) drone positions, (k,) RSSI, in time order) binned by path length:
    (mean position (n, 3), mean RSSI (n,), count (n,))."""
    if len(positions) == 0:
        return np.empty((0, 3)), np.empty(0), np.empty(0)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    path = np.concatenate(([0.0], np.cumsum(steps)))
    index = np.floor(path / bin_m).astype(np.int64)
    _, first, counts = np.unique(index, return_index=True, return_counts=True)
    sums = np.add.reduceat(positions, first, axis=0)
    rssi_sums = np.add.reduceat(rssi, first)
    return sums / counts[:, None], rssi_sums / counts, counts.astype(np.float64)


def position_bound(
    positions: np.ndarray,
    counts: np.ndarray,
    target: tuple[float, float],
    exponent: float,
    *,
    sigma_db: float,
    decorrelation_m: float,
    noise_var_db2: float,
    tx_spread_db: float,
    exponent_spread: float,
) -> float:
    """The bound (m) on the position error from readings at ``positions`` ((n, 3), each
    the mean of ``counts`` readings) of a beacon at ``target`` with true path-loss
    exponent ``exponent``; inf with no reading."""
    if len(positions) == 0:
        return math.inf
    dx = positions[:, 0] - target[0]
    dy = positions[:, 1] - target[1]
    d2 = np.maximum(dx * dx + dy * dy + positions[:, 2] ** 2, 1e-6)
    slope = -10.0 * exponent / _LOG10 / d2
    columns = [slope * -dx, slope * -dy]
    priors = []
    if tx_spread_db > 0:
        columns.append(np.ones(len(d2)))
        priors.append(3.0 / tx_spread_db**2)
    if exponent_spread > 0:
        columns.append(-10.0 * np.log10(np.sqrt(d2)))
        priors.append(3.0 / exponent_spread**2)
    jac = np.column_stack(columns)
    cov = np.diag(noise_var_db2 / counts)
    if sigma_db > 0:
        if decorrelation_m > 0:
            gap = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
            cov = cov + sigma_db**2 * np.exp(-gap / decorrelation_m)
        else:
            cov = cov + np.diag(np.full(len(d2), sigma_db**2) / counts)
    if not np.any(cov):
        return 0.0
    factor = np.linalg.cholesky(cov + 1e-9 * np.eye(len(d2)))
    white = np.linalg.solve(factor, jac)
    fisher = white.T @ white
    fisher[2:, 2:] += np.diag(priors)
    try:
        inverse = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        return math.inf
    trace = float(inverse[0, 0] + inverse[1, 1])
    return math.sqrt(trace) if trace >= 0 else math.inf


def footprint_bound(targets: np.ndarray, bounds: Sequence[float]) -> float:
    """The least footprint radius, over the Welzl radius of ``targets`` ((m, 2)), that
    holds every target's 95 % region for an estimator at the bound with its estimates on
    the true places: the smallest disc holding the discs of radius K95·bᵢ/√2 about the
    targets (bᵢ = √trace of the position bound, so bᵢ/√2 ≤ √λ_max: the region's largest
    half-axis is at least that). NaN for a group of one place; inf where a bound is."""
    points = np.asarray(targets, dtype=np.float64)
    reach = K95 * np.asarray(bounds, dtype=np.float64) / math.sqrt(2.0)
    circle = smallest_enclosing_circle(points)
    if circle.r <= 0.0 or len(reach) != len(points):
        return math.nan
    if not np.all(np.isfinite(reach)):
        return math.inf

    def need(at: np.ndarray) -> float:
        return float(np.max(np.hypot(points[:, 0] - at[0], points[:, 1] - at[1]) + reach))

    # A max of convex functions of the centre is convex, but not smooth: the simplex
    # starts at the Welzl centre sized to the circle, and starts again where it stopped
    # (a simplex can stall on a kink).
    at = np.array([circle.x, circle.y])
    value = need(at)
    for size in (0.25 * circle.r, 0.01 * circle.r):
        simplex = at + np.array([[0.0, 0.0], [size, 0.0], [0.0, size]])
        best = optimize.minimize(
            need, at, method="Nelder-Mead",
            options={"initial_simplex": simplex, "xatol": 1e-7 * circle.r, "fatol": 1e-10,
                     "maxiter": 4000},
        )  # fmt: skip
        if float(best.fun) < value:
            at, value = np.asarray(best.x), float(best.fun)
    return value / circle.r
