"""The fits' sums in C (drone/kernels.py, drone/kernels.c) against plain numpy: the walk's
products at their moments, the damped solve, and the layouts callers pass."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.kernels import (
    WALK_PRODUCTS,
    damped_solve,
    lm_take,
    log10_floored,
    ridge_inverse,
    walk_distances,
    walk_sums,
)
from shared.radio import MIN_DISTANCE_M, RadioModel

pytestmark = pytest.mark.pure

MODEL = RadioModel(tx_power_dbm=-40.0, path_loss_exponent=2.2, shadowing_sigma_db=2.0)


def _readings(k: int, h: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-10.0, 10.0, (2, k, h))
    z = rng.uniform(0.5, 8.0, (k, h))
    tau = -rng.uniform(0.0, 20.0, (k, h))
    p = rng.uniform(-90.0, -40.0, (k, h))
    w = rng.integers(0, 4, (k, h)).astype(float)
    return x, y, z, tau, p, w


def _model(
    theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """The RSSI the walk model predicts, written out (b in column 4)."""
    dx = x - (theta[:, 0:1] + theta[:, 2:3] * tau)
    dy = y - (theta[:, 1:2] + theta[:, 3:4] * tau)
    return MODEL.mean_rssi(dx * dx + dy * dy + z * z) + theta[:, 4:5]


def test_the_walks_sums_are_its_jacobians_weighted_products_at_each_moment() -> None:
    k, h = 7, 53
    x, y, z, tau, p, w = _readings(k, h, 1)
    rng = np.random.default_rng(2)
    theta = np.column_stack(
        [rng.uniform(-5, 5, k), rng.uniform(-5, 5, k), rng.normal(0, 0.3, (k, 2)),
         rng.normal(0, 2, k)]
    )  # fmt: skip
    inv_var = rng.uniform(0.1, 2.0, k)
    rho = walk_distances(theta, x, y, z, tau)
    chi, sums = walk_sums(
        theta, x, y, tau, p, w, rho, log10_floored(rho, MIN_DISTANCE_M**2),
        MODEL.tx_power_dbm, MODEL.path_loss_exponent,
        10.0 * MODEL.path_loss_exponent / math.log(10.0), inv_var,
    )  # fmt: skip
    e = p - _model(theta, x, y, z, tau)
    # The position Jacobian by central differences of the model itself: (jₓ, j_y) is
    # ∂rssi/∂p, so e changes by −j·δp.
    step = 1e-6
    cols = []
    for i in (0, 1):
        d = np.zeros(5)
        d[i] = step
        up, down = _model(theta + d, x, y, z, tau), _model(theta - d, x, y, z, tau)
        cols.append((up - down) / (2 * step))
    jx, jy = cols
    products = {"jx jx": jx * jx, "jx jy": jx * jy, "jy jy": jy * jy, "jx": jx, "jy": jy,
                "1": np.ones_like(jx), "jx e": jx * e, "jy e": jy * e, "e": e}  # fmt: skip
    assert tuple(products) == WALK_PRODUCTS
    wt = w * inv_var[:, None]
    for row, name in enumerate(WALK_PRODUCTS):
        degree = 2 if row < 3 else (0 if name in ("1", "e") else 1)
        for moment in range(degree + 1):
            want = (wt * products[name] * tau**moment).sum(axis=1)
            np.testing.assert_allclose(sums[:, row, moment], want, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(chi, (wt * e * e).sum(axis=1), rtol=1e-12)


def test_without_an_offset_column_the_walk_has_none() -> None:
    x, y, z, tau, p, w = _readings(3, 20, 3)
    theta = np.array([[1.0, 2.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0], [-3.0, 4.0, 0.0, -0.2]])
    ones = np.ones(3)
    rho = walk_distances(theta, x, y, z, tau)
    log_rho = log10_floored(rho, MIN_DISTANCE_M**2)
    args = (MODEL.tx_power_dbm, MODEL.path_loss_exponent, 1.0, ones)
    four = walk_sums(theta, x, y, tau, p, w, rho, log_rho, *args)
    five = walk_sums(np.column_stack([theta, np.zeros(3)]), x, y, tau, p, w, rho, log_rho, *args)
    shifted = walk_sums(np.column_stack([theta, np.ones(3)]), x, y, tau, p, w, rho, log_rho, *args)
    np.testing.assert_array_equal(four[0], five[0])
    assert not np.allclose(four[0], shifted[0])


def test_the_damped_solve_and_inverse_are_numpys_and_a_singular_system_is_no_error() -> None:
    rng = np.random.default_rng(4)
    for n in (3, 4, 5):
        m = rng.normal(size=(9, n, n))
        a = m @ m.transpose(0, 2, 1) + 0.1 * np.eye(n)
        b = rng.normal(size=(9, n))
        lam = rng.uniform(0.0, 3.0, 9)
        damped = a + lam[:, None, None] * (a * np.eye(n)) + 1e-9 * np.eye(n)
        want = np.linalg.solve(damped, b[:, :, None])[:, :, 0]
        np.testing.assert_allclose(damped_solve(a, b, lam, 1e-9), want, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(
            ridge_inverse(a, 1e-9), np.linalg.inv(a + 1e-9 * np.eye(n)), rtol=1e-9, atol=1e-12
        )
        # a strided view (a covariance's position block) is inverted as its copy
        block = ridge_inverse(a[:, 0:2, 0:2], 0.0)
        np.testing.assert_allclose(block, np.linalg.inv(a[:, 0:2, 0:2]), rtol=1e-9, atol=1e-12)
    singular = np.zeros((1, 4, 4))
    assert not np.isfinite(damped_solve(singular, np.ones((1, 4)), np.zeros(1), 0.0)).all()
    assert not np.isfinite(ridge_inverse(singular, 0.0)).all()


def test_a_strided_window_is_summed_as_its_copy() -> None:
    """Callers may pass views of histories (every other reading, a transposed gather):
    the loops take C-ordered arrays only, so a view is copied first and summed exactly as
    its copy."""
    x, y, z, tau, p, w = _readings(4, 40, 5)
    theta = np.zeros((4, 5))
    views = [a[:, ::2] for a in (x, y, z, tau, p, w)]
    copies = [np.ascontiguousarray(a) for a in views]
    out = []
    for xs, ys, zs, ts, ps, ws in (views, copies):
        rho = walk_distances(theta, xs, ys, zs, ts)
        out.append(walk_sums(theta, xs, ys, ts, ps, ws, rho, log10_floored(rho, 1e-4),
                             -40.0, 2.0, 8.0, np.ones(4)))  # fmt: skip
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_an_lm_step_is_taken_where_it_lowers_a_finite_cost_and_lambda_follows() -> None:
    rng = np.random.default_rng(6)
    k, p = 6, 4
    theta, trial = rng.normal(size=(2, k, p))
    cost = np.array([1.0, 1.0, 1.0, 1.0, np.inf, 5.0])
    t_cost = np.array([0.5, 1.0, 2.0, np.nan, 3.0, np.inf])
    chi, t_chi = cost - 0.1, t_cost - 0.1
    a, t_a = rng.normal(size=(2, k, p, p))
    b, t_b = rng.normal(size=(2, k, p))
    lam = np.array([1e-2, 1e-2, 1e-2, 1e-2, 3e-7, 5e6])
    want = [x.copy() for x in (theta, cost, chi, a, b)]
    took = np.array([True, True, False, False, True, False])  # lower or equal, finite
    for x, t in zip(want, (trial, t_cost, t_chi, t_a, t_b), strict=True):
        x[took] = t[took]
    lam_want = np.clip(np.where(took, lam / 3.0, lam * 4.0), 1e-7, 1e7)
    # the trials may come in any layout (a normal matrix gathered by fancy indexing)
    lm_take(theta, trial, cost, t_cost, chi, t_chi, a, np.asfortranarray(t_a), b, t_b, lam)
    for got, x in zip((theta, cost, chi, a, b), want, strict=True):
        np.testing.assert_array_equal(got, x)
    np.testing.assert_array_equal(lam, lam_want)
