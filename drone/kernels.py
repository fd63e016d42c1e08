"""Compiled loops (numba) for the fits' per-reading sums: residuals, Jacobians and their
weighted products in one pass over each beacon's readings, instead of a numpy array per
intermediate. The logarithms stay in numpy, which evaluates them in SIMD (0.9 ns a value
here, against 15 ns for a scalar ``log10`` in a compiled loop).

Every array is (k, H): k beacons (or fit starts), H readings, zero weight past a
beacon's count. θ's layouts are those of the callers: (sₓ, s_y, b, e) for the static fit
(:mod:`drone.static_gls`), (pₓ, p_y, vₓ, v_y) for the moving fit (:mod:`drone.motion_fit`)
and (pₓ, p_y, vₓ, v_y, b) for the motion detector's window fits
(:mod:`drone.motion_windows`), whose readings' times τ are from the fit's reference time.

The kernels are compiled when this module is imported (explicit signatures) and cached
beside it, so a drone process pays the compilation once per install, before its control
loop starts, never during a mission. Reductions may be reordered (``reassoc``: the loops
vectorise); NaN and inf propagate as in numpy (no ``nnan``/``ninf``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar, cast

import numba
import numpy as np

_LN10 = math.log(10.0)
_RHO_FLOOR = 1e-6
"""Squared distances are floored here before the gradient's 1/ρ (a drone over a target)."""

_M = "float64[:, ::1]"
_Array = np.ndarray


_F = TypeVar("_F", bound=Callable[..., object])


def _compiled(signature: str) -> Callable[[_F], _F]:
    """Compiled now for ``signature`` (C-contiguous arrays) and for the same types in
    any layout, cached beside this module; reductions may be reordered, NaN and inf kept.
    The C version is the one the callers' arrays meet (8.4 → 1.2 ns a reading for
    :func:`walk_sums`: its loads vectorise); the other takes a strided view, never a
    "no matching definition"."""
    compile_ = numba.njit(
        [signature, signature.replace("::1]", ":]")],
        cache=True,
        nogil=True,
        fastmath={"reassoc", "contract"},
        error_model="numpy",  # x / 0 is inf or NaN, as in numpy, never an exception
    )
    return cast(Callable[[_F], _F], compile_)


@_compiled(f"float64[:, ::1]({_M}, {_M}, {_M}, {_M}, {_M}, float64[:, ::1])")
def walk_distances(
    theta: _Array, x: _Array, y: _Array, z: _Array, tau: _Array, out: _Array
) -> _Array:  # pragma: no cover
    """ρ² (k, H) into ``out``: the squared distance of each reading from the target at
    p + v·τ (θ columns 0–3: pₓ, p_y, vₓ, v_y), floored at 10⁻⁶."""
    k, h = x.shape
    for r in range(k):
        px, py, vx, vy = theta[r, 0], theta[r, 1], theta[r, 2], theta[r, 3]
        for i in range(h):
            dx = x[r, i] - (px + vx * tau[r, i])
            dy = y[r, i] - (py + vy * tau[r, i])
            out[r, i] = max(dx * dx + dy * dy + z[r, i] * z[r, i], _RHO_FLOOR)
    return out


@_compiled(f"float64[:, ::1]({_M}, {_M}, {_M}, {_M}, float64[:, ::1])")
def static_distances(
    theta: _Array, x: _Array, y: _Array, z: _Array, out: _Array
) -> _Array:  # pragma: no cover
    """ρ² (k, H) into ``out``: the squared distance of each reading from the target at
    (sₓ, s_y) (θ columns 0–1), floored at 10⁻⁶."""
    k, h = x.shape
    for r in range(k):
        sx, sy = theta[r, 0], theta[r, 1]
        for i in range(h):
            dx, dy = x[r, i] - sx, y[r, i] - sy
            out[r, i] = max(dx * dx + dy * dy + z[r, i] * z[r, i], _RHO_FLOOR)
    return out


@_compiled(
    f"Tuple((float64[::1], float64[:, :, ::1], float64[:, ::1]))({_M}, {_M}, {_M}, {_M}, {_M}, "
    f"{_M}, {_M}, float64, float64, float64)"
)
def static_sums(
    theta: _Array,
    x: _Array,
    y: _Array,
    p: _Array,
    w: _Array,
    rho: _Array,
    log_rho: _Array,
    inv_var: float,
    tx: float,
    eps0: float,
) -> tuple[_Array, _Array, _Array]:  # pragma: no cover
    """Weighted least squares of a static target's readings, θ = (sₓ, s_y, b, e):
    rssi = tx + b − 5 (eps0 + e) log10 ρ², weights w · ``inv_var``. Returns χ² (k,),
    the normal matrix JᵀWJ (k, 4, 4) and JᵀWe (k, 4) with J the model's Jacobian and e
    the residual; ``rho``/``log_rho`` are ρ² and log10 ρ² at θ."""
    k, h = x.shape
    chi = np.empty(k)
    a = np.empty((k, 4, 4))
    b = np.empty((k, 4))
    for r in range(k):
        sx, sy = theta[r, 0], theta[r, 1]
        level, eps = tx + theta[r, 2], eps0 + theta[r, 3]
        c = 10.0 * eps / _LN10
        xx = xy = yy = xe_ = ye_ = ee = x1 = y1 = e1 = one = 0.0
        bx = by = b1 = be = q = 0.0
        for i in range(h):
            lg = log_rho[r, i]
            e = p[r, i] - (level - 5.0 * eps * lg)
            g = c / rho[r, i]
            jx, jy, je = g * (x[r, i] - sx), g * (y[r, i] - sy), -5.0 * lg
            wt = w[r, i] * inv_var
            wx, wy, we = wt * jx, wt * jy, wt * je
            xx += wx * jx
            xy += wx * jy
            yy += wy * jy
            xe_ += wx * je
            ye_ += wy * je
            ee += we * je
            x1 += wx
            y1 += wy
            e1 += we
            one += wt
            bx += wx * e
            by += wy * e
            b1 += wt * e
            be += we * e
            q += wt * e * e
        row = a[r]
        row[0, 0], row[0, 1], row[0, 2], row[0, 3] = xx, xy, x1, xe_
        row[1, 0], row[1, 1], row[1, 2], row[1, 3] = xy, yy, y1, ye_
        row[2, 0], row[2, 1], row[2, 2], row[2, 3] = x1, y1, one, e1
        row[3, 0], row[3, 1], row[3, 2], row[3, 3] = xe_, ye_, e1, ee
        b[r, 0], b[r, 1], b[r, 2], b[r, 3] = bx, by, b1, be
        chi[r] = q
    return chi, a, b


@_compiled(
    f"Tuple((float64[::1], float64[:, :, ::1]))({_M}, {_M}, {_M}, {_M}, {_M}, {_M}, {_M}, "
    f"{_M}, float64, float64, float64, float64[::1])"
)
def walk_sums(
    theta: _Array,
    x: _Array,
    y: _Array,
    tau: _Array,
    p: _Array,
    w: _Array,
    rho: _Array,
    log_rho: _Array,
    tx: float,
    eps: float,
    gain: float,
    inv_var: _Array,
) -> tuple[_Array, _Array]:  # pragma: no cover
    """A walking target's readings, θ = (pₓ, p_y, vₓ, v_y[, b]) (b = 0 without a fifth
    column): rssi = tx + b − 5 eps log10 ρ² at the target's place p + v·τ, the position
    Jacobian (jₓ, j_y) = gain·(dx, dy)/ρ², weights w times the row's ``inv_var`` (k,).
    Returns χ² (k,) and the weighted sums (k, 9, 3) of the products
    :data:`WALK_PRODUCTS` at the moments 1, τ, τ²; ``log_rho`` is log10 of ρ² floored
    where the radio model floors it."""
    k, h = x.shape
    chi = np.empty(k)
    out = np.zeros((k, 9, 3))
    offset = theta.shape[1] > 4
    for r in range(k):
        px, py, vx, vy = theta[r, 0], theta[r, 1], theta[r, 2], theta[r, 3]
        level = tx + (theta[r, 4] if offset else 0.0)
        scale = inv_var[r]
        xx = xx_t = xx_t2 = xy = xy_t = xy_t2 = yy = yy_t = yy_t2 = 0.0
        x1 = x1_t = y1 = y1_t = one = xe = xe_t = ye = ye_t = e1 = q = 0.0
        for i in range(h):
            t = tau[r, i]
            dx = x[r, i] - (px + vx * t)
            dy = y[r, i] - (py + vy * t)
            e = p[r, i] - (level - 5.0 * eps * log_rho[r, i])
            g = gain / rho[r, i]
            jx, jy = g * dx, g * dy
            wt = w[r, i] * scale
            wx, wy, we = wt * jx, wt * jy, wt * e
            t2 = t * t
            v = wx * jx
            xx += v
            xx_t += v * t
            xx_t2 += v * t2
            v = wx * jy
            xy += v
            xy_t += v * t
            xy_t2 += v * t2
            v = wy * jy
            yy += v
            yy_t += v * t
            yy_t2 += v * t2
            x1 += wx
            x1_t += wx * t
            y1 += wy
            y1_t += wy * t
            one += wt
            v = wx * e
            xe += v
            xe_t += v * t
            v = wy * e
            ye += v
            ye_t += v * t
            e1 += we
            q += we * e
        s = out[r]
        s[0, 0], s[0, 1], s[0, 2] = xx, xx_t, xx_t2
        s[1, 0], s[1, 1], s[1, 2] = xy, xy_t, xy_t2
        s[2, 0], s[2, 1], s[2, 2] = yy, yy_t, yy_t2
        s[3, 0], s[3, 1] = x1, x1_t
        s[4, 0], s[4, 1] = y1, y1_t
        s[5, 0] = one
        s[6, 0], s[6, 1] = xe, xe_t
        s[7, 0], s[7, 1] = ye, ye_t
        s[8, 0] = e1
        chi[r] = q
    return chi, out


WALK_PRODUCTS = ("jx jx", "jx jy", "jy jy", "jx", "jy", "1", "jx e", "jy e", "e")
"""The rows of :func:`walk_sums`: products of the position Jacobian and the residual e,
each summed at the moments 1, τ, τ² (the products of degree one in J and e, and 1, only
at 1 and τ, where the fits use them; their τ² entries are 0)."""


def log10_floored(rho: np.ndarray, floor: float) -> np.ndarray:
    """log10 of ``rho`` floored at ``floor`` (numpy: SIMD)."""
    return np.log10(np.maximum(rho, floor))


@_compiled("float64[:, ::1](float64[:, :, ::1], float64[:, ::1], float64[::1], float64)")
def damped_solve(a: _Array, b: _Array, lam: _Array, ridge: float) -> _Array:  # pragma: no cover
    """x (k, n) with (A + λ·diag(A) + ridge·I) x = b for each row's small system: Gaussian
    elimination with partial pivoting (a singular system gives inf/NaN, never an error)."""
    k, n = b.shape
    out = np.empty((k, n))
    m = np.empty((n, n + 1))
    for r in range(k):
        for i in range(n):
            for j in range(n):
                m[i, j] = a[r, i, j]
            m[i, i] += lam[r] * a[r, i, i] + ridge
            m[i, n] = b[r, i]
        for c in range(n):
            pivot = c
            for i in range(c + 1, n):
                if abs(m[i, c]) > abs(m[pivot, c]):
                    pivot = i
            if pivot != c:
                for j in range(c, n + 1):
                    m[c, j], m[pivot, j] = m[pivot, j], m[c, j]
            for i in range(c + 1, n):
                f = m[i, c] / m[c, c]
                for j in range(c, n + 1):
                    m[i, j] -= f * m[c, j]
        for i in range(n - 1, -1, -1):
            s = m[i, n]
            for j in range(i + 1, n):
                s -= m[i, j] * out[r, j]
            out[r, i] = s / m[i, i]
    return out


@_compiled("float64[:, :, ::1](float64[:, :, ::1], float64)")
def ridge_inverse(a: _Array, ridge: float) -> _Array:  # pragma: no cover
    """(A + ridge·I)⁻¹ for each row's small matrix: Gauss–Jordan elimination with partial
    pivoting (a singular matrix gives inf/NaN, never an error)."""
    k, n, _ = a.shape
    out = np.empty((k, n, n))
    m = np.empty((n, 2 * n))
    for r in range(k):
        for i in range(n):
            for j in range(n):
                m[i, j] = a[r, i, j]
                m[i, n + j] = 1.0 if i == j else 0.0
            m[i, i] += ridge
        for c in range(n):
            pivot = c
            for i in range(c + 1, n):
                if abs(m[i, c]) > abs(m[pivot, c]):
                    pivot = i
            if pivot != c:
                for j in range(2 * n):
                    m[c, j], m[pivot, j] = m[pivot, j], m[c, j]
            scale = 1.0 / m[c, c]
            for j in range(2 * n):
                m[c, j] *= scale
            for i in range(n):
                if i != c:
                    f = m[i, c]
                    for j in range(2 * n):
                        m[i, j] -= f * m[c, j]
        for i in range(n):
            for j in range(n):
                out[r, i, j] = m[i, n + j]
    return out
