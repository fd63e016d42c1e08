"""Batched Levenberg–Marquardt, shared by the fits of :mod:`drone.static_fit` and
:mod:`drone.motion_fit`: one row of every array per problem, all stepped together."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from drone.kernels import damped_solve, lm_take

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
    # Copies this function owns (it updates them in place, drone.kernels.lm_take).
    theta, lam = _own(theta), _own(lam)
    cost, chi, a, b = (_own(x) for x in evaluate(theta))
    for _ in range(steps):
        trial = theta + damped_solve(a, b, lam, RIDGE)
        # One evaluation at the trial gives its cost and, if it is taken, the normal
        # equations of the next step.
        t_cost, t_chi, t_a, t_b = evaluate(trial)
        lm_take(theta, trial, cost, t_cost, chi, t_chi, a, t_a, b, t_b, lam)
    return theta, lam, cost, chi, a


def _own(x: np.ndarray) -> np.ndarray:
    return np.array(x, dtype=np.float64, order="C")
