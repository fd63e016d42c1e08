"""Every target's position (and velocity) from its RSSI history: the group tracker.

Pure and vectorised over beacons (one row of each array per beacon), so one control
step costs a few dozen numpy operations whatever the size of the group.

Two estimators run side by side for each beacon:

1. **Weighted linear least squares.** For a target s seen from the drone at P = (x, y, z)
   at 3D range D, |P − s|² = D² is linear in the unknowns:

       static   θ = (sₓ, s_y, |s|²):           a = (−2x, −2y, 1)
       moving   s(τ) = s₀ + v·τ, θ = (s₀ₓ, s₀_y, vₓ, v_y, |s₀|², s₀·v, |v|²):
                                               a = (−2x, −2y, −2xτ, −2yτ, 1, 2τ, τ²)

   with b = D̂² − z² − x² − y². D̂² is the mean-unbiased squared range of one reading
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

The EKF is written out over arrays rather than as one filterpy ``ExtendedKalmanFilter``
per beacon: at 1000 beacons a Python loop of filterpy updates costs ~40 ms a step, the
batched form well under 1 ms (bench/step_time.py). The equations are filterpy's.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from drone.motion_fit import MotionFit, MotionFitConfig
from drone.ranging import Range
from drone.vehicle import Pose
from shared.radio import RadioModel

Point = tuple[float, float]

_LN10 = math.log(10.0)
_SMOOTHING = 0.1
"""Weight of a new reading in the smoothed squared range used for early weights."""
_TIME_UNIT_S = 10.0
"""The moving model's τ is counted in units of 10 s so that τ² stays well scaled."""


@dataclass(frozen=True)
class TrackerConfig:
    tx_power_dbm: float = -40.0
    path_loss_exponent: float = 2.0
    shadowing_sigma_db: float = 0.0
    mobile: bool = False
    """Fit the constant-velocity model (a moving group) rather than the static one."""
    relative_noise_floor: float = 1e-4
    """Relative range noise assumed at σ = 0 dB, so the weights stay finite. A radio
    model that states σ = 0 claims exact ranges; the residuals still check it."""
    trust_ratio: float = 0.3
    """A fix is trusted when its standard deviation is below this share of its range."""
    ekf: bool = True
    accel_sigma: float = 0.02
    """White acceleration of a moving target in the EKF (m/s²)."""
    restart_sigmas: float = 5.0
    ekf_start_ratio: float = 0.1
    """The EKF starts from a least-squares fix whose spread is below this share of the
    range (tighter than trust: a filter linearised at a poor fix can lock onto it)."""
    prior_weight: float = 10.0
    """Pseudo-observations of the residual variance at the model's value."""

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


class GroupTracker:
    """Position estimates of every beacon heard (see the module docstring)."""

    def __init__(self, config: TrackerConfig, capacity: int = 16) -> None:
        self.config = config
        self._p = 7 if config.mobile else 3
        self._slots: dict[str, int] = {}
        self._free: list[int] = []
        self._pending: list[tuple[int, float, float]] = []
        self._last_pose: np.ndarray | None = None
        self._last_t = -math.inf
        self._t0: float | None = None
        self._t = 0.0
        self._alloc(capacity)
        s = max(config.log_sigma, config.relative_noise_floor)
        self._s2 = s * s
        self._bias = math.exp(-2.0 * config.log_sigma**2)
        sigma_db = s * 10.0 * config.path_loss_exponent / _LN10
        self._r_db = sigma_db * sigma_db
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

    # -- storage -------------------------------------------------------------------

    def _alloc(self, capacity: int) -> None:
        p, k = self._p, 4 if self.config.mobile else 2
        self._cap = capacity
        self._m = np.zeros((capacity, p, p))
        self._r = np.zeros((capacity, p))
        self._bb = np.zeros(capacity)
        self._n = np.zeros(capacity, dtype=np.int64)
        self._est = np.full((capacity, 2), np.nan)
        self._range = np.full(capacity, np.nan)
        self._smooth = np.full(capacity, np.nan)
        self._used = np.zeros(capacity, dtype=bool)
        self._ekf_on = np.zeros(capacity, dtype=bool)
        self._x = np.zeros((capacity, k))
        self._cov = np.zeros((capacity, k, k))
        self._ekf_t = np.zeros(capacity)

    def _grow(self) -> None:
        old = self._arrays()
        n = self._cap
        self._alloc(2 * n)
        new = self._arrays()
        for a, b in zip(old, new, strict=True):
            b[:n] = a
        if self._fit is not None:
            self._fit.ensure(self._cap)

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return (self._m, self._r, self._bb, self._n, self._est, self._range, self._smooth,
                self._used, self._ekf_on, self._x, self._cov, self._ekf_t)  # fmt: skip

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
            self._used[slot] = True
        return slot

    def forget(self, beacon: str) -> None:
        slot = self._slots.pop(beacon, None)
        if slot is None:
            return
        self._pending = [row for row in self._pending if row[0] != slot]
        for array in (self._m, self._r, self._bb, self._n, self._x, self._cov):
            array[slot] = 0
        self._est[slot] = np.nan
        self._range[slot] = np.nan
        self._smooth[slot] = np.nan
        self._used[slot] = False
        self._ekf_on[slot] = False
        if self._fit is not None:
            self._fit.clear(slot)
        self._free.append(slot)
        self._snapshot = None

    def __len__(self) -> int:
        return len(self._slots)

    # -- input ---------------------------------------------------------------------

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> None:
        """Queue one reading of ``beacon``; it is folded in at the next :meth:`add`,
        with the drone's position at ``t_s`` interpolated between the two steps."""
        if self._t0 is None:
            self._t0 = t_s
        self._pending.append((self._slot(beacon), t_s, rssi_dbm))

    def add(self, pose: Pose, ranges: Mapping[str, Range] | None = None, t_s: float = 0.0) -> None:
        """One control step: the drone is at ``pose`` at ``t_s``; fold in the queued
        readings and refresh the estimates. (``ranges`` is unused: this tracker learns
        from the readings themselves.)"""
        now = np.array([pose.x, pose.y, pose.z])
        before, t_before = self._last_pose, self._last_t
        if before is None or t_s <= t_before:
            before, t_before = now, t_s
        rows = self._pending
        self._pending = []
        self._last_pose, self._last_t = now, t_s
        self._t = t_s
        # A beacon rarely has two readings in one step; when it does, fold them in
        # rounds so that each round touches each beacon once (fancy-index += is unsafe
        # with repeats).
        while rows:
            seen: set[int] = set()
            first: list[tuple[int, float, float]] = []
            later: list[tuple[int, float, float]] = []
            for row in rows:
                (later if row[0] in seen else first).append(row)
                seen.add(row[0])
            batch = np.array(first, dtype=np.float64)
            span = t_s - t_before
            share = (
                np.clip((batch[:, 1] - t_before) / span, 0.0, 1.0)
                if span > 0
                else np.ones(len(batch))
            )
            where = before[None, :] + share[:, None] * (now - before)[None, :]
            self._fold(np.column_stack([batch, where]))
            rows = later
        # Solved every step, whoever looks: the EKFs start from these fixes, so their
        # course must not depend on when a strategy happens to ask.
        self._snapshot = self._solve()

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
        w = 1.0 / (4.0 * self._s2 * pred_sq * pred_sq)
        b = ground_sq - x * x - y * y
        if cfg.mobile:
            assert self._t0 is not None
            tau = (t - self._t0) / _TIME_UNIT_S
            a = np.stack(
                [-2 * x, -2 * y, -2 * x * tau, -2 * y * tau, np.ones_like(x), 2 * tau, tau * tau],
                axis=1,
            )
        else:
            a = np.stack([-2 * x, -2 * y, np.ones_like(x)], axis=1)
        wa = a * w[:, None]
        self._m[slot] += wa[:, :, None] * a[:, None, :]
        self._r[slot] += wa * b[:, None]
        self._bb[slot] += w * b * b
        self._n[slot] += 1
        if cfg.ekf:
            self._ekf_step(slot, t, rssi, x, y, z)

    def _ekf_step(
        self,
        slot: np.ndarray,
        t: np.ndarray,
        rssi: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        z: np.ndarray,
    ) -> None:
        on = self._ekf_on[slot]
        if not on.any():
            return
        slot, t, rssi, x, y, z = slot[on], t[on], rssi[on], x[on], y[on], z[on]
        state, cov = self._x[slot], self._cov[slot]
        if self.config.mobile:
            dt = np.maximum(t - self._ekf_t[slot], 0.0)
            state = state.copy()
            state[:, 0:2] += state[:, 2:4] * dt[:, None]
            q = self.config.accel_sigma**2
            f = np.zeros((len(slot), 4, 4))
            f[:, [0, 1, 2, 3], [0, 1, 2, 3]] = 1.0
            f[:, 0, 2] = f[:, 1, 3] = dt
            cov = f @ cov @ np.transpose(f, (0, 2, 1))
            dt2, dt3 = dt * dt / 2.0, dt**3 / 3.0
            for i, j, v in ((0, 0, dt3), (1, 1, dt3), (2, 2, dt), (3, 3, dt),
                            (0, 2, dt2), (2, 0, dt2), (1, 3, dt2), (3, 1, dt2)):  # fmt: skip
                cov[:, i, j] += q * v
            self._ekf_t[slot] = t
        cfg = self.config
        dx, dy = x - state[:, 0], y - state[:, 1]
        q_sq = dx * dx + dy * dy + z * z
        h = cfg.tx_power_dbm - 5.0 * cfg.path_loss_exponent * np.log10(q_sq)
        gain = 10.0 * cfg.path_loss_exponent / _LN10  # d h / d s = gain · (P − s) / q²
        jac = np.zeros((len(slot), state.shape[1]))
        jac[:, 0] = gain * dx / q_sq
        jac[:, 1] = gain * dy / q_sq
        ph = np.einsum("ijk,ik->ij", cov, jac)
        innovation_var = np.einsum("ij,ij->i", jac, ph) + self._r_db
        k = ph / innovation_var[:, None]
        state = state + k * (rssi - h)[:, None]
        cov = cov - k[:, :, None] * ph[:, None, :]
        self._x[slot] = state
        self._cov[slot] = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))

    # -- output --------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """Every beacon's estimate as of the last :meth:`add`."""
        if self._snapshot is None:
            self._snapshot = self._solve()
        return self._snapshot

    def _solve(self) -> Snapshot:
        ids = tuple(self._slots)
        slots = np.array([self._slots[b] for b in ids], dtype=np.int64)
        m = len(ids)
        positions = np.full((m, 2), np.nan)
        velocities = np.zeros((m, 2))
        sd = np.full(m, np.inf)
        trusted = np.zeros(m, dtype=bool)
        if m == 0:
            return Snapshot(self._t, ids, positions, velocities, sd, trusted, np.zeros(0))
        if self._fit is not None:
            return self._solve_moving(ids, slots)
        p = self._p
        mat, rhs = self._m[slots], self._r[slots]
        n = self._n[slots]
        ok = n > p
        # A singular matrix (too little geometry yet) is not an error: mark it and go on.
        det = np.linalg.det(mat)
        ok &= np.isfinite(det) & (np.abs(det) > 0)
        if ok.any():
            idx = np.flatnonzero(ok)
            try:
                inv = np.linalg.inv(mat[idx])
            except np.linalg.LinAlgError:
                inv = np.linalg.pinv(mat[idx])
            theta = np.einsum("ijk,ik->ij", inv, rhs[idx])
            rss = self._bb[slots[idx]] - 2 * np.einsum("ij,ij->i", theta, rhs[idx])
            rss += np.einsum("ij,ijk,ik->i", theta, mat[idx], theta)
            dof = n[idx] - p
            # Pseudo-observations at the model's variance keep the scale honest while
            # data are few (a handful of residuals can be small by chance); they fade
            # as data come in, so a noise-free mission still becomes certain quickly.
            prior = self.config.prior_weight
            scale = (np.maximum(rss, 0.0) + prior) / (dof + prior)
            if self.config.mobile:
                tau = (self._t - (self._t0 or 0.0)) / _TIME_UNIT_S
                jac = np.zeros((2, p))
                jac[0, 0] = jac[1, 1] = 1.0
                jac[0, 2] = jac[1, 3] = tau
                pos = theta[:, 0:2] + theta[:, 2:4] * tau
                vel = theta[:, 2:4] / _TIME_UNIT_S
                cov2 = np.einsum("ab,ibc,dc->iad", jac, inv, jac) * scale[:, None, None]
            else:
                pos = theta[:, 0:2]
                vel = np.zeros_like(pos)
                cov2 = inv[:, 0:2, 0:2] * scale[:, None, None]
            var = cov2[:, 0, 0] + cov2[:, 1, 1]
            good = np.isfinite(pos).all(axis=1) & np.isfinite(var) & (var >= 0)
            sd_ls = np.where(good, np.sqrt(np.abs(var)), np.inf)
            # Relative to the 3D range: a target right below the drone is no easier to
            # place than one a few metres off, the altitude sets the scale.
            rng = np.sqrt(np.nan_to_num(self._smooth[slots[idx]], nan=0.0))
            trust = good & (sd_ls < self.config.trust_ratio * np.maximum(rng, 1.0))
            positions[idx] = np.where(good[:, None], pos, np.nan)
            velocities[idx] = np.where(good[:, None], vel, 0.0)
            sd[idx] = sd_ls
            trusted[idx] = trust
            if self.config.ekf:
                self._ekf_merge(slots[idx], trust, pos, vel, cov2, sd_ls, positions, velocities,
                                sd, idx, rng)  # fmt: skip
        self._est[slots] = np.where(trusted[:, None], positions, np.nan)
        ranges = self._range[slots]
        return Snapshot(self._t, ids, positions, velocities, sd, trusted, ranges)

    def _solve_moving(self, ids: tuple[str, ...], slots: np.ndarray) -> Snapshot:
        assert self._fit is not None
        fit = self._fit.solve(self._t, slots)
        var = fit.cov[:, 0, 0] + fit.cov[:, 1, 1]
        sd = np.where(np.isfinite(var), np.sqrt(np.abs(var)), np.inf)
        rng = np.sqrt(np.nan_to_num(self._smooth[slots], nan=0.0))
        trusted = fit.trusted & (sd < self.config.trust_ratio * np.maximum(rng, 1.0))
        return Snapshot(self._t, ids, fit.positions, fit.velocities, sd, trusted,
                        self._range[slots])  # fmt: skip

    def _ekf_merge(
        self,
        slots: np.ndarray,
        trust: np.ndarray,
        pos: np.ndarray,
        vel: np.ndarray,
        cov2: np.ndarray,
        sd_ls: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
        sd: np.ndarray,
        idx: np.ndarray,
        ranges_3d: np.ndarray,
    ) -> None:
        on = self._ekf_on[slots]
        if self.config.mobile:
            # Predict the running filters to now for reporting (not stored).
            dt = np.maximum(self._t - self._ekf_t[slots], 0.0)
            ekf_pos = self._x[slots, 0:2] + self._x[slots, 2:4] * dt[:, None]
        else:
            ekf_pos = self._x[slots, 0:2]
        gap = np.hypot(*(ekf_pos - pos).T)
        ekf_var = self._cov[slots, 0, 0] + self._cov[slots, 1, 1]
        ekf_sd = np.sqrt(np.maximum(ekf_var, 0.0))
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
            if self.config.mobile:
                self._x[s] = np.concatenate([pos[start], vel[start]], axis=1)
                cov = np.zeros((len(s), 4, 4))
                cov[:, 0:2, 0:2] = cov2[start]
                cov[:, 2, 2] = cov[:, 3, 3] = 0.05**2
                self._cov[s] = cov
                self._ekf_t[s] = self._t
            else:
                self._x[s] = pos[start]
                self._cov[s] = cov2[start]
        use = self._ekf_on[slots] & ~start
        if use.any():
            k = idx[use]
            positions[k] = ekf_pos[use]
            if self.config.mobile:
                velocities[k] = self._x[slots[use], 2:4]
            c = self._cov[slots[use]]
            sd[k] = np.sqrt(np.maximum(c[:, 0, 0] + c[:, 1, 1], 0.0))

    # -- the Locator protocol of drone.strategies.base ------------------------------

    def estimate(self, beacon: str) -> Point | None:
        snap = self.snapshot()
        try:
            i = snap.ids.index(beacon)
        except ValueError:
            return None
        if not snap.trusted[i]:
            return None
        return (float(snap.positions[i, 0]), float(snap.positions[i, 1]))

    def estimates(self, beacons: Iterable[str]) -> Mapping[str, Point | None]:
        return {b: self.estimate(b) for b in beacons}
