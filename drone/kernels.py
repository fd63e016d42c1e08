"""The fits' per-reading sums: residuals, Jacobians and their weighted products in one
pass over each beacon's readings (C, ``drone/kernels.c``, built with the package as
``drone._kernels``), instead of a numpy array per intermediate. The logarithms stay in
numpy, which evaluates them in SIMD (0.9 ns a value here).

Every (k, H) array holds k beacons (or fit starts) by H readings, zero weight past a
beacon's count. θ's layouts are those of the callers: (sₓ, s_y, b, e) for the static fit
(:mod:`drone.static_gls`), (pₓ, p_y, vₓ, v_y) for the moving fit (:mod:`drone.motion_fit`)
and (pₓ, p_y, vₓ, v_y, b) for the motion detector's window fits
(:mod:`drone.motion_windows`), whose readings' times τ are from the fit's reference time.

The loops read C-ordered float64 arrays; an array that is not (a strided view) is copied
first. Their reductions may be reordered by the compiler (the loops vectorise); NaN and
inf propagate as in numpy, and a singular system gives inf/NaN, never an error.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from drone import _kernels  # type: ignore[attr-defined]

WALK_PRODUCTS = ("jx jx", "jx jy", "jy jy", "jx", "jy", "1", "jx e", "jy e", "e")
"""The rows of :func:`walk_sums`: products of the position Jacobian and the residual e,
summed at the moments 1, τ, τ² where the fits use them — the squares at all three,
jₓ, j_y, jₓe and j_y e at 1 and τ, 1 and e at 1 only; the other entries are 0."""


def _call(kernel: Callable[..., None], *args: object) -> None:
    """``kernel(*args)``; if an array is not C-ordered float64 (the loops refuse it),
    again with such copies of the arrays."""
    try:
        kernel(*args)
    except TypeError:
        kernel(*(np.ascontiguousarray(a, np.float64) if isinstance(a, np.ndarray) else a
                 for a in args))  # fmt: skip


def static_distances(theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """ρ² (k, H): the squared distance of each reading from the target at (sₓ, s_y)
    (θ columns 0–1), floored at 10⁻⁶ (a drone over a target)."""
    out = np.empty(np.shape(x))
    _call(_kernels.distances, theta, x, y, z, None, out)
    return out


def walk_distances(
    theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """ρ² (k, H): the squared distance of each reading from the target at p + v·τ (θ
    columns 0–3: pₓ, p_y, vₓ, v_y), floored at 10⁻⁶."""
    out = np.empty(np.shape(x))
    _call(_kernels.distances, theta, x, y, z, tau, out)
    return out


def static_sums(
    theta: np.ndarray, x: np.ndarray, y: np.ndarray, p: np.ndarray, w: np.ndarray,
    rho: np.ndarray, log_rho: np.ndarray, inv_var: float, tx: float, eps0: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Weighted least squares of a static target's readings, θ = (sₓ, s_y, b, e):
    rssi = tx + b − 5 (eps0 + e) log10 ρ², weights w · ``inv_var``. Returns χ² (k,),
    the normal matrix JᵀWJ (k, 4, 4) and JᵀWe (k, 4) with J the model's Jacobian and e
    the residual; ``rho``/``log_rho`` are ρ² and log10 ρ² at θ."""
    k = len(theta)
    chi, a, b = np.empty(k), np.empty((k, 4, 4)), np.empty((k, 4))
    _call(_kernels.static_sums, theta, x, y, p, w, rho, log_rho, inv_var, tx, eps0, chi, a, b)
    return chi, a, b


def walk_sums(
    theta: np.ndarray, x: np.ndarray, y: np.ndarray, tau: np.ndarray, p: np.ndarray,
    w: np.ndarray, rho: np.ndarray, log_rho: np.ndarray, tx: float, eps: float, gain: float,
    inv_var: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """A walking target's readings, θ = (pₓ, p_y, vₓ, v_y[, b]) (b = 0 without a fifth
    column): rssi = tx + b − 5 eps log10 ρ² at the target's place p + v·τ, the position
    Jacobian (jₓ, j_y) = gain·(dx, dy)/ρ², weights w times the row's ``inv_var`` (k,).
    Returns χ² (k,) and the weighted sums (k, 9, 3) of the products
    :data:`WALK_PRODUCTS` at the moments 1, τ, τ²; ``log_rho`` is log10 of ρ² floored
    where the radio model floors it."""
    k = len(theta)
    chi, out = np.empty(k), np.empty((k, 9, 3))
    _call(
        _kernels.walk_sums, theta, x, y, tau, p, w, rho, log_rho, tx, eps, gain, inv_var, chi,
        out,
    )  # fmt: skip
    return chi, out


def damped_solve(a: np.ndarray, b: np.ndarray, lam: np.ndarray, ridge: float) -> np.ndarray:
    """x (k, n) with (A + λ·diag(A) + ridge·I) x = b for each row's small system (n ≤ 8):
    Gaussian elimination with partial pivoting."""
    out = np.empty(np.shape(b))
    _call(_kernels.damped_solve, a, b, lam, ridge, out)
    return out


def ridge_inverse(a: np.ndarray, ridge: float) -> np.ndarray:
    """(A + ridge·I)⁻¹ for each row's small matrix (n ≤ 8): Gauss–Jordan elimination with
    partial pivoting."""
    out = np.empty(np.shape(a))
    _call(_kernels.ridge_inverse, a, ridge, out)
    return out


def lm_take(
    theta: np.ndarray, trial: np.ndarray, cost: np.ndarray, t_cost: np.ndarray,
    chi: np.ndarray, t_chi: np.ndarray, a: np.ndarray, t_a: np.ndarray, b: np.ndarray,
    t_b: np.ndarray, lam: np.ndarray,
) -> None:  # fmt: skip
    """One Levenberg–Marquardt acceptance, in place (the first array of each pair, and
    ``lam``: C-ordered float64, else TypeError): each row whose trial cost is finite and
    no higher takes the trial's θ, cost, χ², normal matrix and gradient side, its λ
    shrinking 3×; the others' λ grows 4×; λ stays in [10⁻⁷, 10⁷]."""
    trials = (np.ascontiguousarray(x, np.float64) for x in (trial, t_cost, t_chi, t_a, t_b))
    t_x, t_cost, t_chi, t_a, t_b = trials
    _kernels.lm_take(theta, t_x, cost, t_cost, chi, t_chi, a, t_a, b, t_b, lam)


def log10_floored(rho: np.ndarray, floor: float) -> np.ndarray:
    """log10 of ``rho`` floored at ``floor`` (numpy: SIMD)."""
    return np.log10(np.maximum(rho, floor))
