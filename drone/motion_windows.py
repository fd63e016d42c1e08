"""The window tests of the motion detector (:mod:`drone.motion_state`): per beacon, over
one recent window of its readings, three fits about the tracker's estimate — a walk (v
free), rest (v = 0) and the held walk — by a few Gauss–Newton steps, and from their
costs the likelihood ratio of the walk over rest (Λ) and the log likelihood ratio of
rest over the held walk; readings whose residuals hold over blocks count for fewer.
Pure: arrays in, tests out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from shared.radio import RadioModel

if TYPE_CHECKING:
    from drone.motion_state import MotionStateConfig

_LN10 = math.log(10.0)
_PIN = 1e12
"""Prior information that holds a velocity where it is put (a model with v fixed)."""


@dataclass(frozen=True)
class WindowTest:
    """One window's test of the tested beacons (arrays in their order)."""

    velocity: np.ndarray
    """(k, 2) fitted velocity."""
    info: np.ndarray
    """(k, 2, 2) its information (inverse covariance)."""
    wald: np.ndarray
    """(k,) Λ: the likelihood ratio statistic of the walk over rest."""
    rest_nats: np.ndarray
    """(k,) log likelihood ratio of v = 0 over the held velocity (positive: rest)."""
    window_s: float
    valid: np.ndarray
    """(k,) the beacon had enough readings in the window and its fits are finite."""


def window_data(
    ring: tuple[np.ndarray, np.ndarray, int], t_s: float, window_s: float, min_readings: int
) -> tuple[tuple[np.ndarray, ...], np.ndarray] | None:
    """The readings of the last ``window_s`` of each ring ((5, k, K) readings, (k,) heads,
    K): (τ, x, y, z, rssi, weight) as (k, n) arrays and the readings' times (None: no
    ring has ``min_readings`` there)."""
    data, head, k = ring
    inside = data[0] >= t_s - window_s - 1e-9
    n = inside.sum(axis=1)
    if not (n >= min_readings).any():
        return None
    # The newest columns of each ring, as many as the fullest window holds.
    last = int(n.max())
    cols = (head[:, None] - 1 - np.arange(last)[None, :]) % k
    rows = np.arange(len(head))[:, None]
    t, x, y, z, p = (data[i, rows, cols] for i in range(5))
    w = (np.isfinite(t) & (t >= t_s - window_s - 1e-9)).astype(np.float64)
    t, x, y, z, p = (np.nan_to_num(a) for a in (t, x, y, z, p))
    return (np.where(w > 0, t - t_s, 0.0), x, y, z, p, w), t


class WindowTester:
    """The fits and likelihood ratios of one window (see the module docstring)."""

    def __init__(self, model: RadioModel, config: MotionStateConfig) -> None:
        self.model = model
        self.config = config
        self._gain = 10.0 * model.path_loss_exponent / _LN10

    def test(
        self,
        t_s: float,
        window_s: float,
        ring: tuple[np.ndarray, np.ndarray, int],
        slots: np.ndarray,
        start: np.ndarray,
        held: np.ndarray,
        noise_db2: float,
        pose_var_m2: float = 0.0,
    ) -> WindowTest | None:
        """The three fits of ``slots`` over the last ``window_s`` of their ``ring``
        (:meth:`MotionDetector._ring`) and their likelihood ratios (None: no beacon
        has ``min_readings`` there). ``pose_var_m2``: the variance of the drone
        positions the readings are tagged with, which adds (g·σ)² of reading noise at
        the RSSI gradient g = 10ε / (ln 10 · d)."""
        cfg = self.config
        window = window_data(ring, t_s, window_s, cfg.min_readings)
        if window is None:
            return None
        data, t = window
        w = data[5]
        n = w.sum(axis=1)
        ip, iv = 1.0 / cfg.position_prior_m**2, 1.0 / cfg.speed_prior_mps**2
        prior = np.diag([ip, ip, iv, iv, 1.0 / cfg.offset_prior_db**2])
        centre = start.copy()
        centre[:, 2:5] = 0.0
        floor = np.full(len(w), max(noise_db2, cfg.noise_floor_db**2))
        if pose_var_m2 > 0.0:
            x, y, z = data[1:4]
            # A position error σ along the beacon's direction moves the reading's distance
            # d by up to σ: (g σ)² of noise, g² = gain² / d² averaged over the window.
            dx, dy = x - start[:, 0:1], y - start[:, 1:2]
            inv_rho = w / np.maximum(dx * dx + dy * dy + z * z, 1e-6)
            mean_inv = inv_rho.sum(axis=1) / np.maximum(n, 1.0)
            floor = floor + self._gain**2 * pose_var_m2 * mean_inv
        # The walk: v free, and the noise level s² it leaves.
        theta, cost, a, s2, e = self._fit(data, start, prior, centre, floor, None)
        inflation = self._inflation(t, w, e)
        # Rest (v = 0) and the held walk (v = the tracker's), at the same s², the
        # velocity pinned: rest from the walk's place and from the tracker's (rest is as
        # good as its best basin), and the held walk from the walk's place.
        pin = prior.copy()
        pin[2, 2] = pin[3, 3] = _PIN
        starts, centres = [theta, start], [centre, centre]
        # A held walk of zero is the first rest fit itself.
        if held.any():
            at_held = centre.copy()
            at_held[:, 2:4] = held
            starts.append(theta)
            centres.append(at_held)
        times = len(starts)
        centred = np.concatenate(centres)
        first = np.concatenate(starts)
        first[:, 2:4] = centred[:, 2:4]
        _, pinned, _, _, _ = self._fit(
            tuple(np.concatenate([d] * times) for d in data),
            first,
            pin,
            centred,
            np.concatenate([floor] * times),
            np.concatenate([s2] * times),
        )
        costs = pinned.reshape(times, -1)
        cost_rest = np.fmin(costs[0], costs[1])
        cost_held = costs[2] if times == 3 else costs[0]
        return self._ratios(theta, a, inflation, cost, cost_rest, cost_held, n, window_s)

    def _ratios(
        self,
        theta: np.ndarray,
        a: np.ndarray,
        inflation: np.ndarray,
        cost: np.ndarray,
        cost_rest: np.ndarray,
        cost_held: np.ndarray,
        n: np.ndarray,
        window_s: float,
    ) -> WindowTest:
        """The walk's velocity and information, and the likelihood ratios, from the
        three fits' costs."""
        cfg = self.config
        cov = np.linalg.inv(a + 1e-9 * np.eye(5))[:, 2:4, 2:4] * inflation[:, None, None]
        info = np.linalg.inv(cov + 1e-12 * np.eye(2))
        v = theta[:, 2:4]
        # The likelihood ratios, less the priors' share of the costs, per effective
        # reading (the inflation).
        lr_walk = np.maximum(cost_rest - cost, 0.0) / inflation
        lr_rest = 0.5 * (cost_held - cost_rest) / inflation
        finite = np.isfinite(info).all(axis=(1, 2)) & np.isfinite(v).all(axis=1)
        valid = (n >= cfg.min_readings) & finite & np.isfinite(lr_walk) & np.isfinite(lr_rest)
        v = np.where(valid[:, None], v, 0.0)
        # The information scaled so that its quadratic form at v̂ is the likelihood
        # ratio (the curvature the data show along the fitted velocity, not the
        # linearisation's): the group's common velocity is then weighed as the
        # beacons' own tests are.
        wald = np.einsum("ki,kij,kj->k", v, info, v)
        calibre = np.where(wald > 0.0, lr_walk / np.maximum(wald, 1e-300), 0.0)
        info = np.where(valid[:, None, None], info * np.minimum(calibre, 1.0)[:, None, None], 0.0)
        return WindowTest(
            v,
            info,
            np.where(valid, lr_walk, 0.0),
            np.where(valid, lr_rest, 0.0),
            window_s,
            valid,
        )

    def _inflation(self, t: np.ndarray, w: np.ndarray, e: np.ndarray) -> np.ndarray:
        """(k,) how many readings count as one: the residuals' variance of their means
        over blocks of ``block_s`` against their own (≈ 1 for independent noise, the
        readings per block for noise that holds over a block — a shadowing field the
        drone flies through reads as a slow drift), at least 1, at most
        ``inflation_max``."""
        cfg = self.config
        k = len(e)
        start = np.min(np.where(w > 0, t, np.inf), axis=1, keepdims=True)
        block = np.where(w > 0, np.floor((t - start) / cfg.block_s), 0.0).astype(np.int64)
        nb = int(block.max()) + 1 if block.size else 1
        flat = (np.arange(k)[:, None] * nb + block).ravel()
        sums = np.bincount(flat, (e * w).ravel(), k * nb).reshape(k, nb)
        counts = np.bincount(flat, w.ravel(), k * nb).reshape(k, nb)
        used = counts > 0
        between = np.where(used, sums * sums / np.maximum(counts, 1.0), 0.0).sum(axis=1)
        n = w.sum(axis=1)
        within = np.einsum("ij,ij->i", w, e * e)
        ratio = (between / np.maximum(used.sum(axis=1), 1)) / np.maximum(within / n, 1e-300)
        return np.clip(np.nan_to_num(ratio, nan=1.0), 1.0, cfg.inflation_max)

    def _fit(
        self,
        data: tuple[np.ndarray, ...],
        start: np.ndarray,
        prior: np.ndarray,
        centre: np.ndarray,
        floor: np.ndarray,
        s2_fixed: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Gauss–Newton steps from ``start``: (θ, cost, normal matrix, s², residuals).
        The cost is the χ² of the data at s² plus the prior's quadratic term; s² is the
        residual mean square (at least ``floor``, per beacon) unless ``s2_fixed``."""
        cfg = self.config
        tau, x, y, z, p, w = data
        n = w.sum(axis=1)
        theta = start.copy()
        s2 = floor.copy() if s2_fixed is None else s2_fixed
        a = np.zeros((len(theta), 5, 5))
        best = np.full(len(theta), np.inf)
        for step_no in range(cfg.steps + 1):
            dx = x - (theta[:, 0:1] + theta[:, 2:3] * tau)
            dy = y - (theta[:, 1:2] + theta[:, 3:4] * tau)
            rho = np.maximum(dx * dx + dy * dy + z * z, 1e-6)
            e = p - self.model.mean_rssi(rho) - theta[:, 4:5]
            rss = np.einsum("ij,ij->i", w, e * e)
            if s2_fixed is None:
                s2 = np.maximum(floor, rss / np.maximum(n - 5.0, 1.0))
            off = theta - centre
            cost = rss / s2 + np.einsum("ki,ij,kj->k", off, prior, off)
            best = np.where(np.isfinite(cost), np.minimum(best, cost), best)
            g = self._gain / rho
            jac = np.stack([g * dx, g * dy, g * dx * tau, g * dy * tau, np.ones_like(g)], 2)
            jw = jac * (w / s2[:, None])[:, :, None]
            jwt = jw.transpose(0, 2, 1)
            a = jwt @ jac + prior
            if step_no == cfg.steps:
                break
            b = (jwt @ e[:, :, None])[:, :, 0] - off @ prior
            step = np.linalg.solve(a + 1e-9 * np.eye(5), b[:, :, None])[:, :, 0]
            ok = np.asarray(np.isfinite(step).all(axis=1))
            theta = np.where(ok[:, None], theta + step, theta)
        # At a fixed s², the least cost any step reached (a Gauss–Newton step may
        # overshoot); with s² re-estimated, the last.
        return theta, cost if s2_fixed is None else best, a, s2, e
