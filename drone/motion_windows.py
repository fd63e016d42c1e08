"""The window tests of the motion detector (:mod:`drone.motion_state`): per beacon, over
one recent window of its readings, three fits about the tracker's estimate — a walk (v
free), rest (v = 0) and the held walk (v held, or free about the held velocity with the
information the tracker had on it) — by a few Gauss–Newton steps, and from their
costs the likelihood ratio of the walk over rest (Λ) and the log likelihood ratio of
rest over the held walk; readings whose residuals hold over blocks count for fewer.
Pure: arrays in, tests out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from drone.kernels import (
    damped_solve,
    log10_floored,
    ridge_inverse,
    walk_distances,
    walk_sums,
)
from shared.radio import MIN_DISTANCE_M, RadioModel

if TYPE_CHECKING:
    from drone.motion_state import MotionStateConfig

_LN10 = math.log(10.0)
# Where the normal matrix of θ = (x, y, vₓ, v_y, b) lies in the walk fit's sums:
# Σ jₓ², jₓj_y, j_y² at the moments 1 (0–2), τ (3–5), τ² (6–8); Σ jₓ, j_y at 1, τ
# (9–12); Σ 1 (13), all weighted.
_WALK_NORMAL = np.array(
    [[0, 1, 3, 4, 9], [1, 2, 4, 5, 10], [3, 4, 6, 7, 11], [4, 5, 7, 8, 12], [9, 10, 11, 12, 13]]
)
_HELD_FREE = np.array([0, 1, 4])
"""The parameters a fit with v held leaves free: (x, y, b)."""
# Its normal matrix in the sums Σ jₓ², jₓj_y, j_y², jₓ, j_y, 1.
_HELD_NORMAL = np.array([[0, 1, 3], [1, 2, 4], [3, 4, 5]])
# The walk's 14 sums above as (product row, moment) of drone.kernels.walk_sums, and the
# gradient side's Σ jₓe, j_y e at 1, τ and Σ e.
_WALK_ROW = np.array([0, 1, 2, 0, 1, 2, 0, 1, 2, 3, 4, 3, 4, 5])
_WALK_MOMENT = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 0, 0, 1, 1, 0])
_SIDE_ROW = np.array([6, 7, 6, 7, 8])
_SIDE_MOMENT = np.array([0, 0, 1, 1, 0])
_MODEL_FLOOR = MIN_DISTANCE_M * MIN_DISTANCE_M
"""The radio model floors squared distances here (:meth:`RadioModel.mean_rssi`)."""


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


Rings = tuple[np.ndarray, np.ndarray, np.ndarray, int]
"""Every slot's ring of readings (5, slots, K) in C order, the slots wanted (k,), their
heads (k,) and K (:meth:`MotionDetector._ring`)."""


def window_data(
    ring: Rings, t_s: float, window_s: float, min_readings: int
) -> tuple[tuple[np.ndarray, ...], np.ndarray] | None:
    """The readings of the last ``window_s`` of each wanted ring: (τ, x, y, z, rssi,
    weight) as (k, n) arrays in C order and the readings' times (None: no ring has
    ``min_readings`` there)."""
    data, slots, head, k = ring
    inside = data[0, slots] >= t_s - window_s - 1e-9
    n = inside.sum(axis=1)
    if not (n >= min_readings).any():
        return None
    # The newest columns of each ring, as many as the fullest window holds, gathered
    # by flat index: in C order (the compiled sums of drone.kernels read each beacon's
    # readings in a run), 3x faster than a strided gather and its copy.
    last = int(n.max())
    cols = (head[:, None] - 1 - np.arange(last)[None, :]) % k
    gathered = np.take(data.reshape(len(data), -1), slots[:, None] * k + cols, axis=1)
    inside = gathered[0] >= t_s - window_s - 1e-9  # False where the ring is empty (NaN)
    t, x, y, z, p = np.where(inside, gathered, 0.0)
    return (np.where(inside, t - t_s, 0.0), x, y, z, p, inside.astype(np.float64)), t


class WindowTester:
    """The fits and likelihood ratios of one window (see the module docstring)."""

    def __init__(self, model: RadioModel, config: MotionStateConfig) -> None:
        self.model = model
        self.config = config
        self._gain = 10.0 * model.path_loss_exponent / _LN10
        ip, iv = 1.0 / config.position_prior_m**2, 1.0 / config.speed_prior_mps**2
        self._prior = np.diag([ip, ip, iv, iv, 1.0 / config.offset_prior_db**2])
        """The priors' information on θ = (x, y, vₓ, v_y, b), about the tracker's p̂."""

    def test(
        self,
        t_s: float,
        window_s: float,
        ring: Rings,
        slots: np.ndarray,
        start: np.ndarray,
        held: np.ndarray,
        noise_db2: float,
        pose_var_m2: float = 0.0,
        floor_held: bool = False,
        held_info: np.ndarray | None = None,
    ) -> WindowTest | None:
        """The three fits of ``slots`` over the last ``window_s`` of their ``ring``
        (:meth:`MotionDetector._ring`) and their likelihood ratios (None: no beacon
        has ``min_readings`` there). ``pose_var_m2``: the variance of the drone
        positions the readings are tagged with, which adds (g·σ)² of reading noise at
        the RSSI gradient g = 10ε / (ln 10 · d). ``floor_held``: the held velocities are
        weighed as at least the slowest walk (:meth:`_slowest_walk`). ``held_info``:
        (k, 2, 2) the information the tracker had on the held velocities, which the held
        walk's fit then weighs them with (None: held exactly)."""
        cfg = self.config
        window = window_data(ring, t_s, window_s, cfg.min_readings)
        if window is None:
            return None
        data, t = window
        w = data[5]
        n = w.sum(axis=1)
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
        theta, cost, a, s2, e = self._fit(data, start, centre, floor)
        inflation = self._inflation(t, w, e)
        if floor_held:
            # the slowest walk is a hypothesis, not the tracker's: held exactly
            held, held_info = self._slowest_walk(held, theta[:, 2:4]), None
        # Rest (v = 0) and the held walk (v = the tracker's), at the same s², the
        # velocity held: rest from the walk's place and from the tracker's (rest is as
        # good as its best basin), and the held walk from the walk's place.
        starts, centres = [theta, start], [centre, centre]
        at_held = centre.copy()
        at_held[:, 2:4] = held
        # A held walk of zero is the first rest fit itself.
        if held.any():
            starts.append(theta)
            centres.append(at_held)
        times = len(starts)
        pinned = self._held_costs(
            tuple(np.concatenate([d] * times) for d in data),
            np.concatenate(starts),
            np.concatenate(centres),
            np.concatenate([s2] * times),
        )
        costs = pinned.reshape(times, -1)
        cost_rest = np.fmin(costs[0], costs[1])
        cost_held = costs[2] if times == 3 else costs[0]
        if held_info is not None:
            # Held exactly is one of the weighed fit's choices: its cost bounds the
            # weighed one where the steps from the free walk end in a worse basin (Fig. 7
            # at 2 dB, noise seeds 1-50: without the bound seed 43, held at rest at a
            # window's start with its velocity not known, was called standing at 27 s).
            weighed = self._weighed_costs(data, theta, a, at_held, s2, held_info)
            cost_held = np.fmin(cost_held, weighed)
        return self._ratios(theta, a, inflation, cost, cost_rest, cost_held, n, window_s)

    def _slowest_walk(self, held: np.ndarray, fitted: np.ndarray) -> np.ndarray:
        """(k, 2) the held velocities, those slower than ``min_speed_mps`` raised to it
        along their own direction (along the window's fitted velocity where the held
        one is zero)."""
        floor = self.config.min_speed_mps
        speed = np.hypot(held[:, 0], held[:, 1])
        way = np.where((speed > 0.0)[:, None], held, fitted)
        norm = np.hypot(way[:, 0], way[:, 1])
        along = np.where((norm > 0.0)[:, None], way / np.maximum(norm, 1e-300)[:, None], [1.0, 0.0])
        return np.where((speed < floor)[:, None], floor * along, held)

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
        cov = ridge_inverse(a, 1e-9)[:, 2:4, 2:4] * inflation[:, None, None]
        info = ridge_inverse(cov, 1e-12)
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

    def _sums(
        self, theta: np.ndarray, data: tuple[np.ndarray, ...], inv_s2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The readings' χ² at ``theta`` (weights w · ``inv_s2``), their weighted sums
        (:func:`drone.kernels.walk_sums`) and ρ² (the squared distances)."""
        tau, x, y, z, p, w = data
        rho = walk_distances(theta, x, y, z, tau)
        m = self.model
        chi, sums = walk_sums(
            theta, x, y, tau, p, w, rho, log10_floored(rho, _MODEL_FLOOR), m.tx_power_dbm,
            m.path_loss_exponent, self._gain, inv_s2,
        )  # fmt: skip
        return chi, sums, rho

    def _fit(
        self,
        data: tuple[np.ndarray, ...],
        start: np.ndarray,
        centre: np.ndarray,
        floor: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The walk, θ = (p, v, b) free: Gauss–Newton steps from ``start``, and (θ, cost,
        normal matrix, s², residuals) after them. The cost is the χ² of the data at s²,
        the residual mean square (at least ``floor``, per beacon), plus the prior's
        quadratic term."""
        w = data[5]
        prior = self._prior
        n = w.sum(axis=1)
        theta = start.copy()
        ones = np.ones(len(w))
        for step_no in range(self.config.steps + 1):
            # The sums at unit weight, then at 1 / s², s² from their own χ².
            rss, raw, rho = self._sums(theta, data, ones)
            s2 = np.maximum(floor, rss / np.maximum(n - 5.0, 1.0))
            off = theta - centre
            cost = rss / s2 + np.einsum("ki,ij,kj->k", off, prior, off)
            sums = raw / s2[:, None, None]
            # J = (g dx, g dy, g dx τ, g dy τ, 1): its normal matrix from the weighted
            # products of the position parts at the moments 1, τ, τ² (_WALK_NORMAL).
            a = sums[:, _WALK_ROW, _WALK_MOMENT][:, _WALK_NORMAL] + prior
            if step_no == self.config.steps:
                break
            side = sums[:, _SIDE_ROW, _SIDE_MOMENT]
            theta = _step(theta, a, side - off @ prior)
        e = data[4] - self.model.mean_rssi(rho) - theta[:, 4:5]
        return theta, cost, a, s2, e

    def _weighed_costs(
        self,
        data: tuple[np.ndarray, ...],
        walk: np.ndarray,
        normal: np.ndarray,
        centre: np.ndarray,
        s2: np.ndarray,
        info: np.ndarray,
    ) -> np.ndarray:
        """The held walk as the tracker knew it: v free about ``centre``'s with the
        information ``info`` (k, 2, 2), (p, b) free with their priors, at the noise level
        ``s2``; the least cost (χ² plus the priors' terms) its Gauss–Newton steps
        reached. They start from the free walk's fit ``walk`` (normal matrix ``normal``)
        with its velocity and the held one combined by their information, where the
        quadratic model of the cost has its least. A velocity known poorly costs little
        to move off, so rest can beat it only by as much as it was known."""
        prior = np.repeat(self._prior[None], len(walk), axis=0)
        prior[:, 2:4, 2:4] = info
        theta = walk.copy()
        pull = np.einsum("kij,kj->ki", info, centre[:, 2:4] - walk[:, 2:4])
        move = damped_solve(normal[:, 2:4, 2:4] + info, pull, np.zeros(len(walk)), 1e-9)
        theta[:, 2:4] += np.where(np.isfinite(move), move, 0.0)
        inv_s2 = 1.0 / s2
        best = np.full(len(theta), np.inf)
        for step_no in range(self.config.steps + 1):
            chi, sums, _ = self._sums(theta, data, inv_s2)
            off = theta - centre
            cost = chi + np.einsum("ki,kij,kj->k", off, prior, off)
            best = np.where(np.isfinite(cost), np.minimum(best, cost), best)
            if step_no == self.config.steps:
                break
            a = sums[:, _WALK_ROW, _WALK_MOMENT][:, _WALK_NORMAL] + prior
            side = sums[:, _SIDE_ROW, _SIDE_MOMENT] - np.einsum("ki,kij->kj", off, prior)
            theta = _step(theta, a, side)
        return best

    def _held_costs(
        self,
        data: tuple[np.ndarray, ...],
        start: np.ndarray,
        centre: np.ndarray,
        s2: np.ndarray,
    ) -> np.ndarray:
        """A fit with v held at ``centre``'s and (p, b) free, from ``start``, at the noise
        level ``s2``: the least cost (χ² plus the prior's term) that its Gauss–Newton
        steps reached (a step may overshoot)."""
        free = self._prior[np.ix_(_HELD_FREE, _HELD_FREE)]
        theta = start.copy()
        theta[:, 2:4] = centre[:, 2:4]
        inv_s2 = 1.0 / s2
        best = np.full(len(theta), np.inf)
        for step_no in range(self.config.steps + 1):
            chi, sums, _ = self._sums(theta, data, inv_s2)
            off = (theta - centre)[:, _HELD_FREE]
            cost = chi + np.einsum("ki,ij,kj->k", off, free, off)
            best = np.where(np.isfinite(cost), np.minimum(best, cost), best)
            if step_no == self.config.steps:
                break
            # (x, y, b) free: the products jₓ², jₓj_y, j_y², jₓ, j_y, 1 and jₓe, j_y e, e.
            normal = sums[:, 0:6, 0][:, _HELD_NORMAL] + free
            theta[:, _HELD_FREE] = _step(theta[:, _HELD_FREE], normal, sums[:, 6:9, 0] - off @ free)
        return best


def _step(theta: np.ndarray, a: np.ndarray, side: np.ndarray) -> np.ndarray:
    """θ after one Gauss–Newton step on the normal equations (a, side); rows whose
    step is not finite stay."""
    step = damped_solve(a, side, np.zeros(len(a)), 1e-9)
    ok = np.asarray(np.isfinite(step).all(axis=1))
    return np.where(ok[:, None], theta + step, theta)
