"""Batched Levenberg–Marquardt, shared by the fits of :mod:`drone.static_fit` and
:mod:`drone.motion_fit`: one row of every array per problem, all stepped together."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from drone.kernels import damped_solve

RIDGE = 1e-9
"""Added to normal matrices: negligible information, and never a singular matrix."""

Evaluation = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""Cost (with priors), the data's χ², the normal matrix and the gradient side, per row."""


def levenberg_marquardt(
    evaluate: Callable[[np.ndarray], Evaluation],
    theta: np.ndarray,
    lam: np.ndarray,
    steps: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``steps`` damped Gauss–Newton steps from ``theta`` (rows × parameters), each row's
    step taken only where it lowers a finite cost (its damping λ then shrinks 3×, else
    grows 4×); (θ, λ, cost, χ², normal matrix) at the end."""
    cost, chi, a, b = evaluate(theta)
    for _ in range(steps):
        trial = theta + damped_solve(a, b, lam, RIDGE)
        # One evaluation at the trial gives its cost and, if it is taken, the normal
        # equations of the next step.
        t_cost, t_chi, t_a, t_b = evaluate(trial)
        better = np.isfinite(t_cost) & (t_cost <= cost)
        theta = np.where(better[:, None], trial, theta)
        cost = np.where(better, t_cost, cost)
        chi = np.where(better, t_chi, chi)
        a = np.where(better[:, None, None], t_a, a)
        b = np.where(better[:, None], t_b, b)
        lam = np.clip(np.where(better, lam / 3.0, lam * 4.0), 1e-7, 1e7)
    return theta, lam, cost, chi, a
