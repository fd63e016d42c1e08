"""Static targets on a field radio: position, p_t offset and ε offset per beacon.

Each reading i of a beacon, taken with the drone's horizontal position at Pᵢ and its
altitude zᵢ, is modelled in dB, where the noise is additive:

    rssiᵢ = p_t + b − 5 (ε + e) log10(|Pᵢ − s|² + zᵢ²) + u(Pᵢ) + νᵢ

with θ = (sₓ, s_y, b, e): the target's position, its p_t offset and its path-loss-exponent
offset from the nominal model the drone is told (priors b ~ N(0, σ_b²), e ~ N(0, σ_e²)).
Two noises: u, shadowing that belongs to the *place* (the same value where the drone
comes back; correlated over a few metres), and ν, noise that belongs to the *reading*
(fast fading, quantisation; independent). Readings a metre apart under a 5 m
correlation are nearly one reading; counting them as independent is what made the
old tracker certain of wrong fixes.

**The place model.** Space is cut into cubic cells of ``cell_m`` (the assumed
decorrelation length); u is one value per cell and beacon, independent between cells,
variance σ_u²; ν has variance σ_ν² per reading. So the readings of a cell share one
random effect, and the generalised least squares with that covariance (Woodbury per
cell: C⁻¹ = W/σ_ν² − (W1)(1ᵀW) / (σ_ν² (λ + n_c)), λ = σ_ν²/σ_u²) counts a cell's n
readings as n when u is small and as about one when it dominates. σ_ν² and σ_u² are
*estimated* from the residuals of the trusted fits of the whole group (the channel is
common): σ_ν² from the spread within cells, σ_u² from the cell means' excess over
σ_ν²/n — an i.i.d. radio (the paper's) gives σ_u² ≈ 0 and full weight to every reading.
Until enough residuals exist the told shadowing σ is split between the two.

**The fit** is Levenberg–Marquardt on the whole (bounded) history every ``refit_s``;
found, and re-checked every ``scan_s``, by a multi-start scan (a ring of starts round
the drone at the measured range, and the incumbent): the lowest cost wins, and the
*margin* to the best start that ended at a distinct place says how much less likely the
rival basin (a mirror image across a straight leg) is. Readings far off the model
(deep fades) are down-weighted by Huber's rule on their residual. The covariance is
the inverse of the GLS normal matrix, times the beacon's own χ²/dof when that exceeds
1 (a model that fits worse than the noise says is less sure, never more).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.radio import RadioModel

_LN10 = math.log(10.0)
_RIDGE = 1e-9


@dataclass(frozen=True)
class StaticFitConfig:
    offset_prior_db: float = 3.0
    """Standard deviation of the prior on each beacon's p_t offset (dB)."""
    exponent_prior: float = 0.2
    """Standard deviation of the prior on each beacon's ε offset."""
    cell_m: float = 4.0
    """Side of the cells that share one shadowing value (m): the decorrelation length
    the drone assumes."""
    noise_floor_db: float = 0.01
    """The per-reading noise never goes below this (dB): a noise-free radio stays
    well posed."""
    min_readings: int = 8
    refit_s: float = 0.5
    scan_s: float = 3.0
    """A fit is re-checked by a scan this often (s); an untrusted one too."""
    scan_starts: int = 12
    scan_steps: int = 8
    scan_points: int = 160
    scan_budget: int = 6
    margin_min: float = 16.0
    """Cost by which the best fit must beat a distinct rival (a likelihood ratio e^8)."""
    huber_k: float = 3.0
    """Residuals beyond this many σ_ν get Huber's weight k/|z|."""
    history_max: int = 1536
    merge_max: int = 8
    prior_cells: float = 5.0
    group_min: int = 4
    """The offsets' prior is learned from the group once this many fits are trusted."""
    group_inflation: float = 2.0
    offset_floor_db: float = 0.002
    exponent_floor: float = 0.0002
    """Pseudo-cells of the noise estimate at the told σ while data are few."""


@dataclass(frozen=True)
class StaticFitResult:
    positions: np.ndarray
    """(k, 2); NaN before a first fit."""
    cov: np.ndarray
    """(k, 2, 2) position covariance (inf before a first fit)."""
    offsets: np.ndarray
    """(k, 2) p_t offset (dB) and its standard deviation."""
    trusted: np.ndarray
    """(k,) the fit beats every distinct rival by the margin."""


class StaticFit:
    """Per-slot reading histories and fits; slots are small integers of the caller."""

    def __init__(self, model: RadioModel, config: StaticFitConfig, capacity: int = 16) -> None:
        self.model = model
        self.config = config
        told = max(model.shadowing_sigma_db, config.noise_floor_db) ** 2
        self._told = told
        self.noise_var = (0.5 * told + config.noise_floor_db**2, 0.5 * told)
        """(σ_ν², σ_u²): the per-reading and per-place noise variances (dB²) in use."""
        self._prior = np.array([0.0, 0.0, 1.0 / config.offset_prior_db**2,
                                1.0 / config.exponent_prior**2])  # fmt: skip
        self._cells: dict[tuple[int, ...], int] = {}
        self._refit_t = -math.inf
        self._t = 0.0
        self._alloc(capacity, 128)

    # -- storage -------------------------------------------------------------------

    def _alloc(self, capacity: int, history: int) -> None:
        self._cap, self._hist = capacity, history
        self._data = np.zeros((6, capacity, history))
        """Rows x, y, z, rssi, weight, cell."""
        self._n = np.zeros(capacity, dtype=np.int64)
        self._theta = np.zeros((capacity, 4))
        self._cov = np.full((capacity, 4, 4), np.inf)
        self._lam = np.full(capacity, 1e-2)
        self._cost = np.full(capacity, np.inf)
        self._fitted = np.zeros(capacity, dtype=bool)
        self._margin = np.zeros(capacity)
        self._scanned = np.full(capacity, -np.inf)

    def _state(self) -> tuple[np.ndarray, ...]:
        return (self._n, self._theta, self._cov, self._lam, self._cost, self._fitted,
                self._margin, self._scanned)  # fmt: skip

    def ensure(self, capacity: int) -> None:
        if capacity > self._cap:
            self._resize(max(capacity, 2 * self._cap), self._hist)

    def _resize(self, capacity: int, history: int) -> None:
        data, old = self._data, self._state()
        c, h = self._cap, self._hist
        self._alloc(capacity, history)
        self._data[:, :c, :h] = data
        for a, b in zip(old, self._state(), strict=True):
            b[:c] = a

    def clear(self, slot: int) -> None:
        self._n[slot] = 0
        self._theta[slot] = 0.0
        self._cov[slot] = np.inf
        self._lam[slot] = 1e-2
        self._cost[slot] = np.inf
        self._fitted[slot] = False
        self._margin[slot] = 0.0
        self._scanned[slot] = -np.inf

    def _cell(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        size = self.config.cell_m
        keys = zip(*(np.floor(v / size).astype(np.int64).tolist() for v in (x, y, z)),
                   strict=True)  # fmt: skip
        cells = self._cells
        return np.array([cells.setdefault(k, len(cells)) for k in keys], dtype=np.float64)

    def append(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Readings of distinct ``slots``: ``values`` is (k, 5) of t, x, y, z, rssi."""
        full = slots[self._n[slots] >= self._hist]
        if len(full):
            if self._hist < self.config.history_max:
                self._resize(self._cap, min(2 * self._hist, self.config.history_max))
            else:
                for s in full:
                    self._thin(int(s))
        at = self._n[slots]
        self._data[0:4, slots, at] = values[:, 1:5].T
        self._data[4, slots, at] = 1.0
        self._data[5, slots, at] = self._cell(values[:, 1], values[:, 2], values[:, 3])
        self._n[slots] += 1

    def _thin(self, slot: int) -> None:
        """Make room: merge consecutive pairs of the older half taken in the same cell
        (weighted means of position and RSSI; weights summed, up to ``merge_max``);
        if too few can merge, forget the oldest quarter."""
        n = int(self._n[slot])
        rows = self._data[:, slot]
        pairs = (n // 2) // 2
        w, cell = rows[4, : 2 * pairs], rows[5, : 2 * pairs]
        can = ((w[0::2] + w[1::2]) <= self.config.merge_max) & (cell[0::2] == cell[1::2])
        if can.sum() < max(n // 16, 1):
            drop = n // 4
            rows[:, : n - drop] = rows[:, drop:n].copy()
            self._n[slot] = n - drop
            return
        old = rows[:, : 2 * pairs].reshape(6, pairs, 2)
        total = old[4].sum(axis=1)
        merged = np.empty((6, pairs))
        merged[:4] = (old[:4] * old[4]).sum(axis=2) / total
        merged[4] = total
        merged[5] = old[5, :, 0]
        keep = np.empty((6, pairs, 2))
        keep[:, :, 0] = np.where(can, merged, old[:, :, 0])
        keep[:, :, 1] = old[:, :, 1]
        alive = np.stack([np.ones(pairs, dtype=bool), ~can], axis=1).reshape(-1)
        head = keep.reshape(6, -1)[:, alive]
        rest = rows[:, 2 * pairs : n].copy()
        m = head.shape[1]
        rows[:, :m] = head
        rows[:, m : m + rest.shape[1]] = rest
        self._n[slot] = m + rest.shape[1]

    def _window(self, slots: np.ndarray, stride: int = 1) -> tuple[np.ndarray, ...]:
        n = self._n[slots]
        h = int(n.max()) if len(slots) else 0
        if stride <= 1:
            x, y, z, p, w, c = self._data[:, slots, :h]
            return x, y, z, p, np.where(np.arange(h)[None, :] < n[:, None], w, 0.0), c
        cols = (n[:, None] - 1) - stride * np.arange((h + stride - 1) // stride)[None, :]
        ok = cols >= 0
        x, y, z, p, w, c = self._data[:, slots[:, None], np.maximum(cols, 0)]
        return x, y, z, p, np.where(ok, w * stride, 0.0), c

    # -- the fit -------------------------------------------------------------------

    def solve(self, t_s: float, slots: np.ndarray) -> StaticFitResult:
        with np.errstate(all="ignore"):
            self._t = t_s
            cfg = self.config
            if t_s - self._refit_t >= cfg.refit_s - 1e-9:
                self._refit_t = t_s
                live = slots[self._fitted[slots]]
                if len(live):
                    self._estimate_noise(live)
                    self._group_prior(live)
                    self._refine(live, 1)
            trusted = self._trusted(slots)
            every = np.where(trusted, cfg.scan_s, 0.5 * cfg.scan_s)
            due = (self._n[slots] >= cfg.min_readings) & (t_s - self._scanned[slots] >= every)
            if due.any():
                wanted = slots[due]
                order = np.argsort(self._scanned[wanted], kind="stable")
                self._scan(wanted[order[: cfg.scan_budget]])
            return self._result(slots)

    def _pass(
        self, theta: np.ndarray, data: tuple[np.ndarray, ...], ncell: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """GLS cost (with priors), the data's χ², the normal matrix and gradient side."""
        x, y, z, p, w0, c = data
        k, h = x.shape
        var_nu, var_u = self.noise_var
        eps = self.model.path_loss_exponent + theta[:, 3:4]
        dx, dy = x - theta[:, 0:1], y - theta[:, 1:2]
        rho = np.maximum(dx * dx + dy * dy + z * z, 1e-6)
        log_rho = np.log10(rho)
        e = p - (self.model.tx_power_dbm + theta[:, 2:3] - 5.0 * eps * log_rho)
        # Huber: a reading far off the model (a deep fade) counts as k/|z| of one.
        total = var_nu + var_u
        zed = np.abs(e) / math.sqrt(total)
        k_h = self.config.huber_k
        out = zed > k_h
        w = w0 * np.where(out, k_h / np.maximum(zed, 1e-12), 1.0)
        # The weighted square of an outlier is k|z|; Huber's loss is 2k|z| − k²: the
        # difference joins the cost, or a fit that made every reading an outlier
        # would look cheap.
        huber = (w0 * np.where(out, k_h * zed - k_h * k_h, 0.0)).sum(axis=1) * total
        g = 10.0 * eps / (_LN10 * rho)
        jac = np.stack([g * dx, g * dy, np.ones_like(dx), -5.0 * log_rho], axis=2)
        wj = w[:, :, None] * jac
        a = wj.transpose(0, 2, 1) @ jac
        b = (wj.transpose(0, 2, 1) @ e[:, :, None])[:, :, 0]
        chi = np.einsum("kh,kh->k", w * e, e)
        if var_u > 0.0:
            # the shared effect of each (beacon, cell): Woodbury, cell by cell
            key = (np.arange(k)[:, None] * ncell + c.astype(np.int64)).ravel()
            size = k * ncell
            n_c = np.bincount(key, w.ravel(), size).reshape(k, ncell)
            s_e = np.bincount(key, (w * e).ravel(), size).reshape(k, ncell)
            s_j = np.stack(
                [np.bincount(key, wj[:, :, i].ravel(), size) for i in range(4)], axis=1
            ).reshape(k, ncell, 4)
            shrink = var_u / (var_nu + var_u * n_c)
            shrunk = (shrink[:, :, None] * s_j).transpose(0, 2, 1)
            a -= shrunk @ s_j
            b -= (shrunk @ s_e[:, :, None])[:, :, 0]
            chi -= (shrink * s_e * s_e).sum(axis=1)
        a /= var_nu
        b /= var_nu
        chi = (chi + huber) / var_nu
        a += np.diag(self._prior)[None]
        b -= theta * self._prior
        cost = chi + np.einsum("ki,i,ki->k", theta, self._prior, theta)
        return cost, chi, a, b

    def _run(
        self, theta: np.ndarray, lam: np.ndarray, data: tuple[np.ndarray, ...], steps: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        ncell = max(len(self._cells), 1)
        cost, chi, a, b = self._pass(theta, data, ncell)
        eye = np.eye(4)
        for _ in range(steps):
            damped = a + lam[:, None, None] * (a * eye) + _RIDGE * eye
            step = np.linalg.solve(damped, b[:, :, None])[:, :, 0]
            trial = theta + step
            t_cost, t_chi, t_a, t_b = self._pass(trial, data, ncell)
            better = np.isfinite(t_cost) & (t_cost <= cost)
            theta = np.where(better[:, None], trial, theta)
            cost = np.where(better, t_cost, cost)
            chi = np.where(better, t_chi, chi)
            a = np.where(better[:, None, None], t_a, a)
            b = np.where(better[:, None], t_b, b)
            lam = np.clip(np.where(better, lam / 3.0, lam * 4.0), 1e-7, 1e7)
        return theta, lam, cost, chi, a

    def _store(
        self, slots: np.ndarray, theta: np.ndarray, lam: np.ndarray, cost: np.ndarray,
        chi: np.ndarray, a: np.ndarray,
    ) -> None:  # fmt: skip
        self._theta[slots] = theta
        self._lam[slots] = lam
        self._cost[slots] = cost
        dof = np.maximum(self._dof(slots), 1.0)
        scale = np.maximum(chi / dof, 1.0)
        self._cov[slots] = np.linalg.inv(a + _RIDGE * np.eye(4)) * scale[:, None, None]

    def _dof(self, slots: np.ndarray) -> np.ndarray:
        """The χ² degrees of freedom: entries of the history less the two position
        parameters (the offsets have priors). E[rᵀC⁻¹r] counts entries whatever their
        correlation; the correlation is in C, not in the count."""
        return self._n[slots] - 2.0

    def _refine(self, slots: np.ndarray, steps: int) -> None:
        data = self._window(slots)
        theta, lam, cost, chi, a = self._run(self._theta[slots], self._lam[slots], data, steps)
        self._store(slots, theta, lam, cost, chi, a)

    def _scan(self, slots: np.ndarray) -> None:
        cfg = self.config
        k, ring = len(slots), cfg.scan_starts
        stride = max(1, int(self._n[slots].max()) // cfg.scan_points)
        data = self._window(slots, stride)
        rows = np.arange(k)
        last = self._n[slots] - 1
        recent = np.clip(last[:, None] - np.arange(10)[None, :], 0, None)
        d3_sq = self.model.median_distance_sq(self._data[3, slots[:, None], recent])
        px, py, pz = (self._data[i, slots, last] for i in (0, 1, 2))
        ground = np.sqrt(np.maximum(np.median(d3_sq, axis=1) - pz**2, 0.25))
        angles = 2.0 * math.pi * np.arange(ring) / ring
        starts = np.zeros((k, ring + 1, 4))
        starts[:, :ring, 0] = px[:, None] + ground[:, None] * np.cos(angles)[None, :]
        starts[:, :ring, 1] = py[:, None] + ground[:, None] * np.sin(angles)[None, :]
        fitted = self._fitted[slots]
        starts[:, ring] = self._theta[slots]
        many = tuple(np.repeat(d, ring + 1, axis=0) for d in data)
        lam = np.full(k * (ring + 1), 1e-2)
        theta, lam, cost, _, _ = self._run(starts.reshape(-1, 4), lam, many, cfg.scan_steps)
        cost = cost.reshape(k, ring + 1)
        cost[~fitted, ring] = np.inf
        cost = np.where(np.isfinite(cost), cost, np.inf)
        best = np.argmin(cost, axis=1)
        theta3 = theta.reshape(k, ring + 1, 4)
        win = theta3[rows, best]
        full = self._window(slots)
        lam_win = lam.reshape(k, ring + 1)[rows, best]
        win, lam_win, cost_win, chi_win, a_win = self._run(win, lam_win, full, 3)
        self._store(slots, win, lam_win, cost_win, chi_win, a_win)
        sd = np.sqrt(np.abs(self._cov[slots, 0, 0] + self._cov[slots, 1, 1]))
        apart = np.hypot(*(theta3[:, :, 0:2] - win[:, None, 0:2]).transpose(2, 0, 1))
        distinct = apart > np.maximum(1.0, 3.0 * sd)[:, None]
        rival = np.where(distinct, cost, np.inf).min(axis=1)
        # the scan's costs are of a thinned history: scale the margin back to the whole
        self._margin[slots] = (rival - cost[rows, best]) / stride
        self._fitted[slots] = np.isfinite(cost_win)
        self._scanned[slots] = self._t

    def _estimate_noise(self, slots: np.ndarray) -> None:
        """σ_ν² from the spread within cells, σ_u² from the cell means' excess over
        σ_ν²/n and over the fit's own uncertainty projected on the cell (J̄ Σ J̄ᵀ: a fit
        a little off leaves a little systematic residual in every cell), pooled over
        the trusted fits, each shrunk toward the told σ by ``prior_cells``."""
        good = slots[self._trusted(slots)]
        if not len(good):
            return
        x, y, z, p, w, c = self._window(good)
        theta = self._theta[good]
        eps = self.model.path_loss_exponent + theta[:, 3:4]
        dx, dy = x - theta[:, 0:1], y - theta[:, 1:2]
        rho = np.maximum(dx * dx + dy * dy + z * z, 1e-6)
        log_rho = np.log10(rho)
        e = p - (self.model.tx_power_dbm + theta[:, 2:3] - 5.0 * eps * log_rho)
        g = 10.0 * eps / (_LN10 * rho)
        jac = np.stack([g * dx, g * dy, np.ones_like(dx), -5.0 * log_rho], axis=2)
        ncell = max(len(self._cells), 1)
        key = (np.arange(len(good))[:, None] * ncell + c.astype(np.int64)).ravel()
        size = len(good) * ncell
        n_c = np.bincount(key, w.ravel(), size)
        entries = np.bincount(key, (w > 0).ravel().astype(np.float64), size)
        s_e = np.bincount(key, (w * e).ravel(), size)
        s_ee = np.bincount(key, (w * e * e).ravel(), size)
        s_j = np.stack(
            [np.bincount(key, (w * jac[:, :, i]).ravel(), size) for i in range(4)], axis=1
        )
        owner = np.repeat(np.arange(len(good)), ncell)
        used = n_c > 0
        n_c, s_e, s_ee, entries = n_c[used], s_e[used], s_ee[used], entries[used]
        j_mean = s_j[used] / n_c[:, None]
        leverage = np.einsum("ci,cij,cj->c", j_mean, self._cov[good][owner[used]], j_mean)
        mean = s_e / n_c
        # An entry of w merged readings has variance σ_ν²/w: Σ w (e − mean)² has the
        # expectation (entries − 1) σ_ν² per cell.
        within = float((s_ee - n_c * mean * mean).sum())
        within_dof = float((entries - 1.0).clip(min=0.0).sum())
        cfg = self.config
        floor = cfg.noise_floor_db**2
        prior = cfg.prior_cells
        var_nu = (within + prior * 0.5 * self._told) / (within_dof + prior) + floor
        # Robustly: the median of a χ²₁ is 0.455, so one wrong fit among the trusted
        # cannot inflate it.
        excess = float(np.median(mean * mean - np.nan_to_num(leverage))) / 0.455
        excess -= var_nu / float(np.median(n_c))
        cells = len(n_c)
        var_u = max((cells * excess + prior * 0.5 * self._told) / (cells + prior), 0.0)
        self.noise_var = (var_nu, var_u)

    def _group_prior(self, slots: np.ndarray) -> None:
        """The offsets' prior from the group itself (empirical Bayes): the beacons'
        offsets are draws of one population, so the spread of the trusted fits'
        offsets less their own variance (times ``group_inflation``, plus a floor) is
        the prior of each, never wider than the configured one. A radio whose
        transmitters agree (the paper's) learns that they do, and the offsets stop
        costing geometry; one whose transmitters differ keeps a wide prior."""
        cfg = self.config
        cov = self._cov[slots]
        good = slots[self._fitted[slots] & np.isfinite(cov[:, 2, 2]) & np.isfinite(cov[:, 3, 3])]
        wide = np.array([1.0 / cfg.offset_prior_db**2, 1.0 / cfg.exponent_prior**2])
        if len(good) < cfg.group_min:
            self._prior[2:] = wide
            return
        theta, cov = self._theta[good], self._cov[good]
        for i, floor in ((2, cfg.offset_floor_db), (3, cfg.exponent_floor)):
            values, own = theta[:, i], float(np.median(cov[:, i, i]))
            # A robust spread (1.4826 MAD): a fit in a wrong basin does not widen it.
            mad = 1.4826 * float(np.median(np.abs(values - np.median(values))))
            var = cfg.group_inflation * max(mad * mad - own, 0.0) + floor**2
            self._prior[i] = max(1.0 / var, wide[i - 2])

    def _trusted(self, slots: np.ndarray) -> np.ndarray:
        cov = self._cov[slots]
        ok = np.isfinite(cov[:, 0, 0]) & np.isfinite(cov[:, 1, 1])
        return self._fitted[slots] & ok & (self._margin[slots] >= self.config.margin_min)

    def _result(self, slots: np.ndarray) -> StaticFitResult:
        fitted = self._fitted[slots]
        positions = np.where(fitted[:, None], self._theta[slots, 0:2], np.nan)
        cov = np.where(fitted[:, None, None], self._cov[slots, 0:2, 0:2], np.inf)
        offsets = np.stack(
            [self._theta[slots, 2], np.sqrt(np.abs(self._cov[slots, 2, 2]))], axis=1
        )
        return StaticFitResult(positions, cov, offsets, self._trusted(slots))
