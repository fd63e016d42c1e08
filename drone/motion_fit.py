"""Moving targets from their RSSI history: a maximum-likelihood fit per target.

A target of a moving group drifts at a constant velocity, s(t) = p + v·(t − t_ref),
and each reading of its beacon is modelled where the shadowing noise is Gaussian, in dB:

    rssiᵢ = p_t − 5ε log10(|Pᵢ − s(tᵢ)|² + zᵢ²) + νᵢ,   νᵢ ~ N(0, σ²)

with Pᵢ the drone's horizontal position and zᵢ its altitude at the reading. The fit
keeps every reading (t, x, y, z, rssi) and minimises, for θ = (pₓ, p_y, vₓ, v_y) with p
the position now,

    C(θ) = Σᵢ wᵢ (rssiᵢ − hᵢ(θ))² / σ²  +  |v|² / σ_v²

by Levenberg–Marquardt: one damped Gauss–Newton step per control step on the whole
history (the problem changes little between steps, so one step a period keeps the fit
converged). That is the maximum-likelihood fit itself, not a filter's one-pass
linearisation: early readings, taken while the estimate was poor, are relinearised at
the current estimate every step. The velocity prior N(0, σ_v²) (``speed_prior_mps``)
keeps an early fit from explaining noise by speed. The covariance is the inverse of the
normal matrix, scaled by the observed residual variance (a model that does not fit
says so through a larger spread).

Why not the linear least squares of :mod:`drone.tracking` with a velocity term: the
constant-velocity form |P − s₀ − vτ|² = D² is linear only in 7 parameters (s₀, v,
|s₀|², s₀·v, |v|²) whose last three are free of the first four; under shadowing noise
that fit stays too uncertain to trust for minutes (measured, σ = 2 dB, the Fig. 7 case:
median position error 10 m at 60 s). The four-parameter likelihood is the efficient one.

**Basins.** C has several local minima while the geometry is poor — the mirror image
of a target across a straight leg of the drone's path explains its ranges equally well.
So a fit is found, and re-checked, by a *scan*: Levenberg–Marquardt started from
``scan_starts`` points on a ring round the drone at the measured range (and from the
current fit), ``scan_steps`` steps each; the lowest cost wins. The *margin* is the cost
of the best start that ended at a distinct place minus the winner's: a fit is trusted
only when that margin exceeds ``margin_min`` (the mirror is that much less likely) and
its spread is small. A fit that is not yet trusted, or whose residuals stop fitting
the noise model, is scanned again every ``rescan_s``; at most ``scan_budget`` targets
are scanned per step, so a large group does not stall a step.

Memory: at most ``history_max`` entries per target; past it, the older half's readings
are merged in consecutive pairs (weighted means, weights ``w`` summed) up to
``merge_max`` readings an entry, and then the oldest are forgotten: memory is bounded
(1024 entries × 48 bytes a target) and the history slides over the last ~400 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drone.history import SlotHistories, thin, window
from drone.kernels import log10_floored, ridge_inverse, walk_distances, walk_sums
from drone.lm import RIDGE, levenberg_marquardt
from shared.radio import MIN_DISTANCE_M, RadioModel

_LN10 = math.log(10.0)
# Where the entries of the normal matrix and gradient side of θ = (x, y, vₓ, v_y) lie in
# the (product, moment) sums of drone.kernels.walk_sums: products jₓ², jₓj_y, j_y² (rows
# 0-2) and jₓe, j_y e (rows 6-7); moments 1, τ, τ². Entry (i, j) pairs the position parts
# i mod 2, j mod 2 at the moment of τ^(i//2 + j//2).
_POSITION = np.array([0, 1, 0, 1])
_NORMAL_PRODUCT = np.array([[0, 1], [1, 2]])[_POSITION[:, None], _POSITION[None, :]]
_NORMAL_MOMENT = (np.arange(4) // 2)[:, None] + (np.arange(4) // 2)[None, :]
_SIDE_PRODUCT = 6 + _POSITION
_SIDE_MOMENT = np.arange(4) // 2
_MODEL_FLOOR = MIN_DISTANCE_M * MIN_DISTANCE_M
"""The radio model floors squared distances here (:meth:`RadioModel.mean_rssi`)."""


@dataclass(frozen=True)
class MotionFitConfig:
    sigma_floor_db: float = 1e-3
    """The model's shadowing σ is floored here, so a noise-free radio stays well posed."""
    speed_prior_mps: float = 0.2
    """Standard deviation of the prior on each velocity component (m/s)."""
    min_readings: int = 12
    scan_starts: int = 12
    scan_steps: int = 10
    rescan_s: float = 2.0
    """A fit that is not trusted is scanned again this often (s)…"""
    recheck_s: float = 6.0
    """…and a trusted one this often, in case a better basin has appeared (s)."""
    refit_s: float = 0.5
    """Every fit takes a Levenberg–Marquardt step this often (s); in between it is
    carried forward at its velocity (and a scan may restart it)."""
    scan_budget: int = 4
    """At most this many targets are scanned in one step."""
    scan_points: int = 120
    """A scan fits a thinned copy of the history of about this many readings."""
    group_prior: bool = True
    """Learn the velocity prior from the group's trusted fits (see ``_group_prior``)."""
    group_min: int = 4
    group_inflation: float = 2.0
    group_floor_mps: float = 0.01
    speed_sigmas: float = 3.0
    """A fit faster than this many prior standard deviations is not trusted."""
    margin_min: float = 16.0
    """Cost by which the best fit must beat a distinct rival (a likelihood ratio e^8)."""
    misfit_z: float = 5.0
    """Residuals this many standard deviations above the noise model count as a misfit."""
    history_max: int = 1024
    merge_max: int = 4
    """Readings merged into one entry at most when a history is full (see _thin)."""
    prior_weight: float = 10.0
    """Pseudo-observations of the residual variance at σ² (as in drone.tracking)."""


@dataclass(frozen=True)
class FitResult:
    """The fits of the requested slots, arrays in the order of the slots."""

    positions: np.ndarray
    """(m, 2) position now; NaN before a first fit."""
    velocities: np.ndarray
    """(m, 2) velocity (zero before a first fit)."""
    cov: np.ndarray
    """(m, 2, 2) covariance of the position (inf before a first fit)."""
    trusted: np.ndarray
    """(m,) the fit beats every distinct rival by the margin and fits the noise model."""
    velocity_cov: np.ndarray
    """(m, 2, 2) covariance of the velocity (inf before a first fit)."""


Data = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class MotionFit(SlotHistories):
    """Per-slot histories and fits; slots are small integers chosen by the caller."""

    def __init__(
        self,
        model: RadioModel,
        config: MotionFitConfig,
        capacity: int = 16,
        history: int = 256,
        pose_var_m2: float = 0.0,
    ) -> None:
        """``pose_var_m2``: the variance of the drone positions the readings are tagged
        with (m²), reading noise to the misfit test (:meth:`_misfit_chi2`)."""
        self.model = model
        self.config = config
        self._pose_var = pose_var_m2
        self._r = max(model.shadowing_sigma_db, config.sigma_floor_db) ** 2
        self._gain = 10.0 * model.path_loss_exponent / _LN10
        self._v_mean = np.zeros(2)
        self._v_info = np.eye(2) / config.speed_prior_mps**2
        self._t_ref = 0.0
        self._refit_t = -math.inf
        self._alloc(capacity, history)

    # -- storage -------------------------------------------------------------------

    def _alloc(self, capacity: int, history: int) -> None:
        self._cap, self._hist = capacity, history
        self._data = np.zeros((6, capacity, history))
        """Rows t, x, y, z, rssi, weight."""
        self._n = np.zeros(capacity, dtype=np.int64)
        self._theta = np.zeros((capacity, 4))
        self._fitted = np.zeros(capacity, dtype=bool)
        self._lam = np.ones(capacity)
        self._cov = np.zeros((capacity, 4, 4))
        self._cost = np.full(capacity, np.inf)
        self._misfit = np.zeros(capacity, dtype=bool)
        self._margin = np.zeros(capacity)
        self._scanned = np.full(capacity, -np.inf)

    def _state(self) -> tuple[np.ndarray, ...]:
        return (self._n, self._theta, self._fitted, self._lam, self._cov, self._cost,
                self._misfit, self._margin, self._scanned)  # fmt: skip

    def clear(self, slot: int) -> None:
        self._n[slot] = 0
        self._fitted[slot] = False
        self._cost[slot] = np.inf
        self._margin[slot] = 0.0
        self._misfit[slot] = False
        self._scanned[slot] = -np.inf

    def append(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Readings of distinct ``slots``: ``values`` is (k, 5) of t, x, y, z, rssi."""
        self._make_room(slots, self.config.history_max)
        at = self._n[slots]
        self._data[:5, slots, at] = values.T
        self._data[5, slots, at] = 1.0
        self._n[slots] += 1

    def _thin(self, slot: int) -> None:
        """Make room in a full history (:func:`drone.history.thin`)."""
        self._n[slot] = thin(self._data[:, slot], int(self._n[slot]), 5, self.config.merge_max)

    def solve(self, t_s: float, slots: np.ndarray) -> FitResult:
        """Advance every fit to ``t_s``, take one LM step each, scan where needed."""
        # Degenerate geometry gives inf/NaN costs and singular matrices; the fit checks
        # them (a step that does not lower a finite cost is refused), so no warnings.
        with np.errstate(all="ignore"):
            return self._solve(t_s, slots)

    def _solve(self, t_s: float, slots: np.ndarray) -> FitResult:
        shift = t_s - self._t_ref
        if shift:
            self._theta[:, 0:2] += self._theta[:, 2:4] * shift
            f = np.eye(4)
            f[0, 2] = f[1, 3] = shift
            self._cov = f @ self._cov @ f.T
        self._t_ref = t_s
        cfg = self.config
        trusted = self._trusted(slots)
        refit = t_s - self._refit_t >= cfg.refit_s - 1e-9
        if refit:
            self._refit_t = t_s
            self._group_prior()
        live = slots[self._fitted[slots]] if refit else slots[:0]
        if len(live):
            self._step(live)
            trusted = self._trusted(slots)
        every = np.where(trusted, cfg.recheck_s, cfg.rescan_s)
        due = (self._n[slots] >= cfg.min_readings) & (t_s - self._scanned[slots] >= every)
        if due.any():
            wanted = slots[due]
            order = np.argsort(self._scanned[wanted], kind="stable")
            self._scan(wanted[order[: cfg.scan_budget]])
        return self._result(slots)

    def _window(self, slots: np.ndarray, stride: int = 1) -> Data:
        """The (k, H) histories of ``slots`` (:func:`drone.history.window`)."""
        t, x, y, z, p, w = window(self._data, self._n, slots, 5, stride)
        return t, x, y, z, p, w

    def _pass(
        self, theta: np.ndarray, data: Data, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cost (with the prior), χ² of the data, normal matrix and gradient side;
        ``tau`` the readings' times from t_ref. The normal matrix comes from the sums of
        the position Jacobian's products at the moments 1, τ, τ² (its velocity part is
        the position part times τ): :func:`drone.kernels.walk_sums`."""
        _, x, y, z, p, w = data
        rho = walk_distances(theta, x, y, z, tau)
        chi2, sums = walk_sums(
            theta, x, y, tau, p, w, rho, log10_floored(rho, _MODEL_FLOOR),
            self.model.tx_power_dbm, self.model.path_loss_exponent, self._gain,
            np.full(len(x), 1.0 / self._r),
        )  # fmt: skip
        dv = theta[:, 2:4] - self._v_mean
        cost = chi2 + np.einsum("ki,ij,kj->k", dv, self._v_info, dv)
        a = sums[:, _NORMAL_PRODUCT, _NORMAL_MOMENT]
        a[:, 2:4, 2:4] += self._v_info
        b = sums[:, _SIDE_PRODUCT, _SIDE_MOMENT]
        b[:, 2:4] -= dv @ self._v_info
        return cost, chi2, a, b

    def _residuals(
        self, theta: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, p: np.ndarray,
        tau: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """(dx, dy, ρ², e) of readings taken at (x, y, z), ``tau`` from t_ref, under
        ``theta``: the drone's offset from the target then, the squared distance and the
        residual (dB)."""
        dx = x - (theta[:, 0:1] + theta[:, 2:3] * tau)
        dy = y - (theta[:, 1:2] + theta[:, 3:4] * tau)
        rho = np.maximum(dx * dx + dy * dy + z * z, 1e-6)
        return dx, dy, rho, p - self.model.mean_rssi(rho)

    def _run(
        self, theta: np.ndarray, lam: np.ndarray, data: Data, steps: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``steps`` Levenberg–Marquardt steps from ``theta``; (θ, λ, cost, χ², normal)."""
        tau = data[0] - self._t_ref
        return levenberg_marquardt(lambda t: self._pass(t, data, tau), theta, lam, steps)

    def _store(
        self, slots: np.ndarray, theta: np.ndarray, lam: np.ndarray, cost: np.ndarray,
        chi2: np.ndarray, a: np.ndarray, data: Data,
    ) -> None:  # fmt: skip
        cfg = self.config
        self._theta[slots] = theta
        self._lam[slots] = lam
        self._cost[slots] = cost
        dof = np.maximum(data[5].sum(axis=1) - 4.0, 1.0)
        misfit_chi2 = self._misfit_chi2(theta, data) if self._pose_var > 0.0 else chi2
        self._misfit[slots] = (misfit_chi2 - dof) > cfg.misfit_z * np.sqrt(2.0 * dof)
        scale = (chi2 + cfg.prior_weight) / (dof + cfg.prior_weight)
        # The ridge keeps a direction the data do not see (a target on the line of a
        # straight leg) invertible: its variance comes out huge, so the fit is not
        # trusted - never a singular-matrix error.
        self._cov[slots] = ridge_inverse(a, RIDGE) * scale[:, None, None]

    def _misfit_chi2(self, theta: np.ndarray, data: Data) -> np.ndarray:
        """(k,) χ² of the readings at ``theta`` against the radio's noise plus what the
        error of their tagged positions adds, (g·σ)² at the RSSI gradient g = 10ε /
        (ln 10 · d). A radio told noise-free still reads the drone where it was told it
        is: in a distributed mission a beacon whose pose of a reading's time comes late
        carries the drone's published pose forward (every reading made so: 0.02-0.12 dB off
        at the 90th percentile), and against the 10⁻³ dB floor alone every such fit is a
        misfit: none is trusted, and the motion detector, which tests trusted fits only,
        never tests."""
        t, x, y, z, p, w = data
        _, _, rho, e = self._residuals(theta, x, y, z, p, t - self._t_ref)
        var = self._r + self._gain**2 * self._pose_var / rho
        return np.einsum("ij,ij->i", w * e / var, e)

    def _step(self, slots: np.ndarray) -> None:
        data = self._window(slots)
        theta, lam, cost, chi2, a = self._run(self._theta[slots], self._lam[slots], data, 1)
        self._store(slots, theta, lam, cost, chi2, a, data)

    def _scan(self, slots: np.ndarray) -> None:
        """Multi-start fits of ``slots``; the best wins, the margin says by how much."""
        cfg = self.config
        k, ring = len(slots), cfg.scan_starts
        stride = max(1, int(self._n[slots].max()) // cfg.scan_points)
        data = self._window(slots, stride)
        # The ring: round the drone's latest position, at the latest ranges' median
        # (column 0 of a thinned window is each history's latest reading).
        rows = np.arange(k)
        last = self._n[slots] - 1
        recent = np.clip(last[:, None] - np.arange(10)[None, :], 0, None)
        d3_sq = self.model.median_distance_sq(self._data[4, slots[:, None], recent])
        px, py, pz = (self._data[i, slots, last] for i in (1, 2, 3))
        ground = np.sqrt(np.maximum(np.median(d3_sq, axis=1) - pz**2, 0.25))
        angles = 2.0 * math.pi * np.arange(ring) / ring
        # Starts at rest and, once the group's drift is known, at the group's velocity.
        drifts = [np.zeros(2)]
        group = self._group_velocity()
        if group is not None:
            drifts.append(group)
        n = ring * len(drifts)
        starts = np.zeros((k, n + 1, 4))
        for i, v in enumerate(drifts):
            part = slice(i * ring, (i + 1) * ring)
            starts[:, part, 0] = px[:, None] + ground[:, None] * np.cos(angles)[None, :]
            starts[:, part, 1] = py[:, None] + ground[:, None] * np.sin(angles)[None, :]
            starts[:, part, 2:4] = v
        starts[:, n] = self._theta[slots]
        fitted = self._fitted[slots]
        t, x, y, z, p, w = (np.repeat(d, n + 1, axis=0) for d in data)
        lam = np.full(k * (n + 1), 1e-2)
        lam.reshape(k, n + 1)[:, n] = np.where(fitted, self._lam[slots], 1e-2)
        theta, lam, cost, _, _ = self._run(
            starts.reshape(-1, 4), lam, (t, x, y, z, p, w), cfg.scan_steps
        )
        cost = cost.reshape(k, n + 1)
        cost[~fitted, n] = np.inf  # no incumbent to keep
        cost = np.where(np.isfinite(cost), cost, np.inf)
        best = np.argmin(cost, axis=1)
        theta3 = theta.reshape(k, n + 1, 4)
        win = theta3[rows, best]
        # The winner, refined on the whole history, becomes the fit.
        full = self._window(slots)
        lam_win = lam.reshape(k, n + 1)[rows, best]
        win, lam_win, cost_win, chi2_win, a_win = self._run(win, lam_win, full, 2)
        self._store(slots, win, lam_win, cost_win, chi2_win, a_win, full)
        sd = np.sqrt(np.abs(self._cov[slots, 0, 0] + self._cov[slots, 1, 1]))
        apart = np.hypot(*(theta3[:, :, 0:2] - win[:, None, 0:2]).transpose(2, 0, 1))
        distinct = apart > np.maximum(1.0, 3.0 * sd)[:, None]
        rival = np.where(distinct, cost, np.inf).min(axis=1)
        self._margin[slots] = rival - cost[rows, best]
        self._fitted[slots] = np.isfinite(cost[rows, best])
        self._scanned[slots] = self._t_ref

    def _trusted(self, slots: np.ndarray) -> np.ndarray:
        cfg = self.config
        speed = np.hypot(self._theta[slots, 2], self._theta[slots, 3])
        return (
            self._fitted[slots]
            & ~self._misfit[slots]
            & (self._margin[slots] >= cfg.margin_min)
            & (speed <= cfg.speed_sigmas * cfg.speed_prior_mps)
        )

    def _group_prior(self) -> None:
        """The velocity prior from the group itself (empirical Bayes), once enough fits
        are trusted: the targets of a group drift alike, so the spread of the trusted
        fits' velocities (less their own uncertainty, times ``group_inflation``, plus
        ``group_floor_mps``²) is the prior of each. A group whose velocities scatter
        gets a wide prior; one that drifts in a common direction learns that direction.
        A robust centre (the median) and a 3σ gate keep a wrong fit from steering it."""
        cfg = self.config
        default = (np.zeros(2), np.eye(2) / cfg.speed_prior_mps**2)
        used = np.flatnonzero(self._n > 0)
        good = used[self._trusted(used)]
        if not cfg.group_prior or len(good) < max(cfg.group_min, len(used) // 2):
            self._v_mean, self._v_info = default
            return
        v = self._theta[good, 2:4]
        centre = np.median(v, axis=0)
        floor = cfg.group_floor_mps**2 * np.eye(2)
        spread = (v - centre).T @ (v - centre) / len(v) + floor
        d2 = np.einsum("ki,ij,kj->k", v - centre, np.linalg.inv(spread), v - centre)
        keep = d2 <= 9.0
        if keep.sum() < cfg.group_min:
            self._v_mean, self._v_info = default
            return
        v, own = v[keep], self._cov[good[keep], 2:4, 2:4].mean(axis=0)
        centre = v.mean(axis=0)
        scatter = (v - centre).T @ (v - centre) / max(len(v) - 1, 1) - own
        w, u = np.linalg.eigh(0.5 * (scatter + scatter.T))
        scatter = (u * np.maximum(w, 0.0)) @ u.T
        cov = cfg.group_inflation * scatter + floor
        self._v_mean, self._v_info = centre, np.linalg.inv(cov)

    def _group_velocity(self) -> np.ndarray | None:
        """The median velocity of the trusted fits (three at least), or None."""
        used = np.flatnonzero(self._n > 0)
        good = used[self._trusted(used)]
        if len(good) < 3:
            return None
        return np.median(self._theta[good, 2:4], axis=0)

    def _result(self, slots: np.ndarray) -> FitResult:
        fitted = self._fitted[slots]
        positions = np.where(fitted[:, None], self._theta[slots, 0:2], np.nan)
        velocities = np.where(fitted[:, None], self._theta[slots, 2:4], 0.0)
        cov = np.where(fitted[:, None, None], self._cov[slots, 0:2, 0:2], np.inf)
        velocity_cov = np.where(fitted[:, None, None], self._cov[slots, 2:4, 2:4], np.inf)
        return FitResult(positions, velocities, cov, self._trusted(slots), velocity_cov)
