"""Every target's position (and velocity) from its RSSI history: the group tracker.

Pure and vectorised over beacons (one row of each array per beacon), so one control
step costs a few dozen numpy operations whatever the size of the group.

**A static group** — two estimators run side by side for each beacon:

1. **Weighted linear least squares.** For a target s seen from the drone at P = (x, y, z)
   at 3D range D, |P − s|² = D² is linear in θ = (sₓ, s_y, |s|²): a = (−2x, −2y, 1),
   b = D̂² − z² − x² − y². D̂² is the mean-unbiased squared range of one reading
   (shared.radio: D̂²·e^(−2s²), s = σ ln10 / (10ε)), and each row is weighted by the
   inverse of its variance, Var(D̂²) ≈ 4 s² D⁴ — far readings are worth much less than
   near ones. The normal equations are accumulated per beacon (M += w aaᵀ, r += w a b),
   so memory does not grow with time. The covariance of θ is M⁻¹ scaled by the
   observed residual variance (so a noise-free mission is certain after a few samples
   and a noisy one only once the data say so); a fix is *trusted* when its standard
   deviation is small against its range. A straight path makes M singular (the mirror
   ambiguity): the fix is then untrusted, never wrong silently.

2. **An extended Kalman filter in the log domain**, started from the trusted
   least-squares fix. The shadowing is Gaussian in dB, so the EKF's measurement is the
   RSSI itself, h(s) = p_t − 5ε log10(|P − s|² + z²) with R = σ²; that is the noise
   model the least squares only approximates (it weighs a log-normal D̂² as if it were
   Gaussian), and at σ = 4 dB it halves the error of the fix. A filter whose estimate
   drifts more than a few standard deviations from the least-squares fix is restarted
   from it.

   The EKF is written out over arrays rather than as one filterpy
   ``ExtendedKalmanFilter`` per beacon: at 1000 beacons a Python loop of filterpy
   updates costs ~40 ms a step, the batched form well under 1 ms (bench/step_time.py).
   The equations are filterpy's.

Once a beacon's EKF runs, its estimate is the EKF's, updated at every reading; its
least-squares fix then only serves the restart check and the trust flag, so it is
solved every ``check_s`` (on the mission clock: the course of the filters does not
depend on when a strategy asks) rather than every step. A beacon without a running
EKF is solved every step.

**A moving group** (``mobile``): each target is fitted with a constant-velocity model
by maximum likelihood in the log domain, see :mod:`drone.motion_fit`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from drone.motion_fit import MotionFit, MotionFitConfig
from drone.ranging import Range, rounds, without_slot
from drone.vehicle import Pose
from shared.radio import RadioModel

Point = tuple[float, float]

_LN10 = math.log(10.0)
_MIN_RANGE_SQ = 1e-4
"""Squared ranges are floored here (shared.radio clamps distances to 0.01 m)."""
_SMOOTHING = 0.1
"""Weight of a new reading in the smoothed squared range used for early weights."""


@dataclass(frozen=True)
class TrackerConfig:
    tx_power_dbm: float = -40.0
    path_loss_exponent: float = 2.0
    shadowing_sigma_db: float = 0.0
    mobile: bool = False
    """Fit a constant-velocity model per target (a moving group, drone.motion_fit)."""
    relative_noise_floor: float = 1e-4
    """Relative range noise assumed at σ = 0 dB, so the weights stay finite. A radio
    model that states σ = 0 claims exact ranges; the residuals still check it."""
    trust_ratio: float = 0.3
    """A fix is trusted when its standard deviation is below this share of its range."""
    ekf: bool = True
    restart_sigmas: float = 5.0
    ekf_start_ratio: float = 0.1
    """The EKF starts from a least-squares fix whose spread is below this share of the
    range (tighter than trust: a filter linearised at a poor fix can lock onto it)."""
    prior_weight: float = 10.0
    """Pseudo-observations of the residual variance at the model's value."""
    check_s: float = 1.0
    """How often a beacon whose EKF runs has its least-squares fix re-solved (s)."""

    @classmethod
    def from_radio(cls, radio: RadioModel, mobile: bool) -> TrackerConfig:
        return cls(
            tx_power_dbm=radio.tx_power_dbm,
            path_loss_exponent=radio.path_loss_exponent,
            shadowing_sigma_db=radio.shadowing_sigma_db,
            mobile=mobile,
        )

    @property
    def log_sigma(self) -> float:
        return self.shadowing_sigma_db * _LN10 / (10.0 * self.path_loss_exponent)


@dataclass(frozen=True)
class Snapshot:
    """Every tracked beacon at one time, as arrays in the order of ``ids``."""

    t_s: float
    ids: tuple[str, ...]
    positions: np.ndarray
    """(m, 2) best estimate now; NaN where there is none yet."""
    velocities: np.ndarray
    """(m, 2) estimated velocity (zero for the static model)."""
    sd: np.ndarray
    """(m,) standard deviation of the position (m): √(trace of its covariance)."""
    trusted: np.ndarray
    """(m,) the estimate is backed by enough geometry and data."""
    ranges: np.ndarray
    """(m,) the latest 2D range of each beacon (m), from its newest reading."""
    version: int = 0
    """Changes whenever the positions may have (a cache key for the strategy)."""

    def index(self) -> Mapping[str, int]:
        """Row of each id (cached on the id tuple)."""
        return _index(self.ids)


_INDEX_CACHE: dict[int, tuple[tuple[str, ...], dict[str, int]]] = {}


def _index(ids: tuple[str, ...]) -> dict[str, int]:
    hit = _INDEX_CACHE.get(id(ids))
    if hit is not None and hit[0] is ids:
        return hit[1]
    index = {b: i for i, b in enumerate(ids)}
    if len(_INDEX_CACHE) > 64:
        _INDEX_CACHE.clear()
    _INDEX_CACHE[id(ids)] = (ids, index)
    return index


class GroupTracker:
    """Position estimates of every beacon heard (see the module docstring)."""

    def __init__(self, config: TrackerConfig, capacity: int = 16) -> None:
        self.config = config
        self._slots: dict[str, int] = {}
        self._free: list[int] = []
        self._pending: list[float] = []
        """Queued readings, flat: slot, time, RSSI, slot, …"""
        self._queued: set[int] = set()
        self._repeats = False
        self._last_pose: np.ndarray | None = None
        self._last_t = -math.inf
        self._t = 0.0
        self._checked = -math.inf
        self._version = 0
        self._ids: tuple[str, ...] | None = None
        self._rows = np.zeros(0, dtype=np.int64)
        s = max(config.log_sigma, config.relative_noise_floor)
        self._s2 = s * s
        self._bias = math.exp(-2.0 * config.log_sigma**2)
        sigma_db = s * 10.0 * config.path_loss_exponent / _LN10
        self._r_db = sigma_db * sigma_db
        self._gain = 10.0 * config.path_loss_exponent / _LN10
        self._snapshot: Snapshot | None = None
        self._fit: MotionFit | None = None
        if config.mobile:
            self._fit = MotionFit(
                MotionFitConfig(
                    tx_power_dbm=config.tx_power_dbm,
                    path_loss_exponent=config.path_loss_exponent,
                    sigma_db=config.shadowing_sigma_db,
                ),
                capacity,
            )
        self._alloc(capacity)

    # -- storage -------------------------------------------------------------------

    def _alloc(self, capacity: int) -> None:
        self._cap = capacity
        self._m = np.zeros((capacity, 3, 3))
        self._r = np.zeros((capacity, 3))
        self._bb = np.zeros(capacity)
        self._n = np.zeros(capacity, dtype=np.int64)
        self._est = np.full((capacity, 2), np.nan)
        self._range = np.full(capacity, np.nan)
        self._smooth = np.full(capacity, np.nan)
        self._ekf_on = np.zeros(capacity, dtype=bool)
        self._ekf = np.zeros((capacity, 5))
        """Per beacon: the EKF's state sₓ, s_y and covariance P00, P01 (= P10), P11."""
        self._pos = np.full((capacity, 2), np.nan)
        self._sd = np.full(capacity, np.inf)
        self._trusted = np.zeros(capacity, dtype=bool)

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return (self._m, self._r, self._bb, self._n, self._est, self._range, self._smooth,
                self._ekf_on, self._ekf, self._pos, self._sd, self._trusted)  # fmt: skip

    def _grow(self) -> None:
        old = self._arrays()
        n = self._cap
        self._alloc(2 * n)
        for a, b in zip(old, self._arrays(), strict=True):
            b[:n] = a
        if self._fit is not None:
            self._fit.ensure(self._cap)

    def _slot(self, beacon: str) -> int:
        slot = self._slots.get(beacon)
        if slot is None:
            if self._free:
                slot = self._free.pop()
            else:
                slot = len(self._slots)
                if slot >= self._cap:
                    self._grow()
            self._slots[beacon] = slot
            self._ids = None
        return slot

    def forget(self, beacon: str) -> None:
        slot = self._slots.pop(beacon, None)
        if slot is None:
            return
        self._pending = without_slot(self._pending, 3, slot)
        for array in (self._m, self._r, self._bb, self._n, self._ekf):
            array[slot] = 0
        self._est[slot] = self._pos[slot] = np.nan
        self._range[slot] = self._smooth[slot] = np.nan
        self._sd[slot] = np.inf
        self._trusted[slot] = self._ekf_on[slot] = False
        if self._fit is not None:
            self._fit.clear(slot)
        self._free.append(slot)
        self._ids = None
        self._snapshot = None

    def __len__(self) -> int:
        return len(self._slots)

    # -- input ---------------------------------------------------------------------

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> None:
        """Queue one reading of ``beacon``; it is folded in at the next :meth:`add`,
        with the drone's position at ``t_s`` interpolated between the two steps."""
        slot = self._slots.get(beacon)
        if slot is None:
            slot = self._slot(beacon)
        if slot in self._queued:
            self._repeats = True
        else:
            self._queued.add(slot)
        self._pending.extend((slot, t_s, rssi_dbm))

    def add(self, pose: Pose, ranges: Mapping[str, Range] | None = None, t_s: float = 0.0) -> None:
        """One control step: the drone is at ``pose`` at ``t_s``; fold in the queued
        readings and refresh the estimates. (``ranges`` is unused: this tracker learns
        from the readings themselves.)"""
        now = np.array([pose.x, pose.y, pose.z])
        before, t_before = self._last_pose, self._last_t
        if before is None or t_s <= t_before:
            before, t_before = now, t_s
        rows = self._pending
        repeats = self._repeats
        self._pending, self._repeats = [], False
        self._queued.clear()
        self._last_pose, self._last_t = now, t_s
        self._t = t_s
        # Degenerate input (a drone at zero altitude right over a target, a singular
        # matrix) yields inf/NaN that the checks below turn into "no fix": not warnings.
        with np.errstate(all="ignore"):
            if rows:
                self._fold_rows(rows, repeats, before, t_before, now, t_s)
            # Solved every step, whoever looks: the EKFs start from these fixes, so
            # their course must not depend on when a strategy happens to ask.
            self._snapshot = self._solve()

    def _fold_rows(
        self,
        rows: list[float],
        repeats: bool,
        before: np.ndarray,
        t_before: float,
        now: np.ndarray,
        t_s: float,
    ) -> None:
        batch = np.fromiter(rows, np.float64, len(rows)).reshape(-1, 3)
        span = t_s - t_before
        share = (
            np.clip((batch[:, 1] - t_before) / span, 0.0, 1.0) if span > 0 else np.ones(len(batch))
        )
        where = before[None, :] + share[:, None] * (now - before)[None, :]
        full = np.column_stack([batch, where])
        # A beacon rarely has two readings in one step; when it does, fold them in
        # rounds so that each round touches each beacon once (fancy-index += is
        # unsafe with repeats).
        for pick in rounds(batch[:, 0].astype(np.int64)) if repeats else [None]:
            self._fold(full if pick is None else full[pick])

    def _fold(self, batch: np.ndarray) -> None:
        cfg = self.config
        slot = batch[:, 0].astype(np.int64)
        t, rssi, x, y, z = batch[:, 1], batch[:, 2], batch[:, 3], batch[:, 4], batch[:, 5]
        ten_eps = 10.0 * cfg.path_loss_exponent
        d3_sq = 10.0 ** (2.0 * (cfg.tx_power_dbm - rssi) / ten_eps) * self._bias
        ground_sq = d3_sq - z * z
        self._range[slot] = np.sqrt(np.maximum(ground_sq, 0.0))
        # Weight by the range predicted from a trusted fix, else by a smoothed range: a
        # weight from the noisy reading itself favours the readings that happen to be
        # short, and that bias would stay in the sums for good.
        # The smoothed value is taken *before* this reading joins it, so the weight
        # never depends on the reading it weighs.
        before = self._smooth[slot]
        known = np.isfinite(before)
        self._smooth[slot] = np.where(known, before + _SMOOTHING * (d3_sq - before), d3_sq)
        if self._fit is not None:
            self._fit.append(slot, np.column_stack([t, x, y, z, rssi]))
            return
        est = self._est[slot]
        have = np.isfinite(est[:, 0])
        pred_sq = np.where(
            have,
            (x - est[:, 0]) ** 2 + (y - est[:, 1]) ** 2 + z * z,
            np.where(known, np.maximum(before, z * z + 1.0), 2.0 * z * z),
        )
        pred_sq = np.maximum(pred_sq, _MIN_RANGE_SQ)
        w = 1.0 / (4.0 * self._s2 * pred_sq * pred_sq)
        b = ground_sq - x * x - y * y
        a = np.stack([-2 * x, -2 * y, np.ones_like(x)], axis=1)
        wa = a * w[:, None]
        self._m[slot] += wa[:, :, None] * a[:, None, :]
        self._r[slot] += wa * b[:, None]
        self._bb[slot] += w * b * b
        self._n[slot] += 1
        if cfg.ekf:
            self._ekf_step(slot, rssi, x, y, z)

    def _ekf_step(
        self, slot: np.ndarray, rssi: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray
    ) -> None:
        on = self._ekf_on[slot]
        if not on.any():
            return
        if not on.all():
            slot, rssi, x, y, z = slot[on], rssi[on], x[on], y[on], z[on]
        sx, sy, c00, c01, c11 = self._ekf[slot].T
        cfg = self.config
        dx, dy = x - sx, y - sy
        q_sq = dx * dx + dy * dy + z * z
        innovation = rssi - (cfg.tx_power_dbm - 5.0 * cfg.path_loss_exponent * np.log10(q_sq))
        # d h / d s = gain · (P − s) / q²; P Hᵀ, S = H P Hᵀ + R, K = P Hᵀ / S,
        # x += K (z − h), P −= K (P Hᵀ)ᵀ — for a 2-state filter, entry by entry (P stays
        # symmetric: K₀ (PHᵀ)₁ = K₁ (PHᵀ)₀).
        g = self._gain / q_sq
        jx, jy = g * dx, g * dy
        ph0, ph1 = c00 * jx + c01 * jy, c01 * jx + c11 * jy
        s = jx * ph0 + jy * ph1 + self._r_db
        k0, k1 = ph0 / s, ph1 / s
        new = np.stack([sx + k0 * innovation, sy + k1 * innovation,
                        c00 - k0 * ph0, c01 - k0 * ph1, c11 - k1 * ph1], axis=1)  # fmt: skip
        self._ekf[slot] = new
        self._pos[slot] = new[:, 0:2]
        self._sd[slot] = np.sqrt(np.maximum(new[:, 2] + new[:, 4], 0.0))
        self._version += 1

    # -- output --------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """Every beacon's estimate as of the last :meth:`add`."""
        if self._snapshot is None:
            with np.errstate(all="ignore"):
                self._snapshot = self._solve()
        return self._snapshot

    def _order(self) -> tuple[tuple[str, ...], np.ndarray]:
        if self._ids is None:
            self._ids = tuple(self._slots)
            self._rows = np.array([self._slots[b] for b in self._ids], dtype=np.int64)
            self._version += 1
        return self._ids, self._rows

    def _solve(self) -> Snapshot:
        ids, slots = self._order()
        if not ids:
            empty = np.zeros((0, 2))
            return Snapshot(self._t, ids, empty, empty, np.zeros(0), np.zeros(0, bool),
                            np.zeros(0), self._version)  # fmt: skip
        if self._fit is not None:
            return self._solve_moving(ids, slots)
        check = self._t - self._checked >= self.config.check_s - 1e-9
        if check:
            self._checked = self._t
            todo = slots
        else:
            todo = slots[~self._ekf_on[slots]]
        if len(todo):
            self._least_squares(todo)
        positions = self._pos[slots]
        return Snapshot(
            self._t,
            ids,
            positions,
            np.zeros_like(positions),
            self._sd[slots],
            self._trusted[slots],
            self._range[slots],
            self._version,
        )

    def _least_squares(self, slots: np.ndarray) -> None:
        """Solve the fixes of ``slots``: position, spread, trust; start or restart EKFs."""
        self._version += 1
        mat, rhs = self._m[slots], self._r[slots]
        n = self._n[slots]
        ok = n > 3
        # A singular matrix (too little geometry yet) is not an error: mark it and go on.
        det = np.linalg.det(mat)
        ok &= np.isfinite(det) & (np.abs(det) > 0)
        self._pos[slots] = np.where(self._ekf_on[slots, None], self._pos[slots], np.nan)
        self._sd[slots] = np.inf
        self._trusted[slots] = False
        if not ok.any():
            self._est[slots] = np.nan
            return
        idx = np.flatnonzero(ok)
        sl = slots[idx]
        try:
            inv = np.linalg.inv(mat[idx])
        except np.linalg.LinAlgError:
            inv = np.linalg.pinv(mat[idx])
        theta = np.einsum("ijk,ik->ij", inv, rhs[idx])
        rss = self._bb[sl] - 2 * np.einsum("ij,ij->i", theta, rhs[idx])
        rss += np.einsum("ij,ijk,ik->i", theta, mat[idx], theta)
        dof = n[idx] - 3
        # Pseudo-observations at the model's variance keep the scale honest while
        # data are few (a handful of residuals can be small by chance); they fade
        # as data come in, so a noise-free mission still becomes certain quickly.
        prior = self.config.prior_weight
        scale = (np.maximum(rss, 0.0) + prior) / (dof + prior)
        pos = theta[:, 0:2]
        cov2 = inv[:, 0:2, 0:2] * scale[:, None, None]
        var = cov2[:, 0, 0] + cov2[:, 1, 1]
        good = np.isfinite(pos).all(axis=1) & np.isfinite(var) & (var >= 0)
        sd_ls = np.where(good, np.sqrt(np.abs(var)), np.inf)
        # Relative to the 3D range: a target right below the drone is no easier to
        # place than one a few metres off, the altitude sets the scale.
        rng = np.sqrt(np.nan_to_num(self._smooth[sl], nan=0.0))
        trust = good & (sd_ls < self.config.trust_ratio * np.maximum(rng, 1.0))
        self._pos[sl] = np.where(good[:, None], pos, np.nan)
        self._sd[sl] = sd_ls
        self._trusted[sl] = trust
        if self.config.ekf:
            self._ekf_merge(sl, trust, pos, cov2, sd_ls, rng)
        self._est[slots] = np.where(self._trusted[slots, None], self._pos[slots], np.nan)

    def _ekf_merge(
        self,
        slots: np.ndarray,
        trust: np.ndarray,
        pos: np.ndarray,
        cov2: np.ndarray,
        sd_ls: np.ndarray,
        ranges_3d: np.ndarray,
    ) -> None:
        on = self._ekf_on[slots]
        ekf = self._ekf[slots]
        gap = np.hypot(*(ekf[:, 0:2] - pos).T)
        ekf_sd = np.sqrt(np.maximum(ekf[:, 2] + ekf[:, 4], 0.0))
        # Restart only a filter that has clearly lost the target (a mirror image, a
        # start from a poor fix): both estimates carry noise, so the test adds both
        # spreads; a small disagreement is what the EKF is for.
        limit = self.config.restart_sigmas * (sd_ls + ekf_sd) + 0.5
        drifted = on & trust & (gap > limit)
        ready = trust & (sd_ls < self.config.ekf_start_ratio * np.maximum(ranges_3d, 1.0))
        start = ready & (~on | drifted)
        if start.any():
            s = slots[start]
            self._ekf_on[s] = True
            c = cov2[start]
            c01 = 0.5 * (c[:, 0, 1] + c[:, 1, 0])
            self._ekf[s] = np.column_stack([pos[start], c[:, 0, 0], c01, c[:, 1, 1]])
        use = self._ekf_on[slots] & ~start
        if use.any():
            u = slots[use]
            self._pos[u] = self._ekf[u, 0:2]
            self._sd[u] = np.sqrt(np.maximum(self._ekf[u, 2] + self._ekf[u, 4], 0.0))

    def _solve_moving(self, ids: tuple[str, ...], slots: np.ndarray) -> Snapshot:
        assert self._fit is not None
        fit = self._fit.solve(self._t, slots)
        var = fit.cov[:, 0, 0] + fit.cov[:, 1, 1]
        sd = np.where(np.isfinite(var), np.sqrt(np.abs(var)), np.inf)
        rng = np.sqrt(np.nan_to_num(self._smooth[slots], nan=0.0))
        trusted = fit.trusted & (sd < self.config.trust_ratio * np.maximum(rng, 1.0))
        self._version += 1
        return Snapshot(self._t, ids, fit.positions, fit.velocities, sd, trusted,
                        self._range[slots], self._version)  # fmt: skip

    # -- the Locator protocol of drone.strategies.base ------------------------------

    def estimate(self, beacon: str) -> Point | None:
        snap = self.snapshot()
        i = snap.index().get(beacon)
        if i is None or not snap.trusted[i]:
            return None
        return (float(snap.positions[i, 0]), float(snap.positions[i, 1]))

    def estimates(self, beacons: Iterable[str]) -> Mapping[str, Point | None]:
        return {b: self.estimate(b) for b in beacons}
