"""Static targets on a field radio: position, p_t offset and ε offset per beacon.

Each reading i of a beacon, taken with the drone at Pᵢ = (xᵢ, yᵢ, zᵢ), is modelled in
dB, where the noise is additive:

    rssiᵢ = p_t + b − 5 (ε + e) log10(|Pᵢ,xy − s|² + zᵢ²) + u(Pᵢ) + νᵢ

with θ = (sₓ, s_y, b, e): the target's position, its p_t offset and its path-loss-exponent
offset from the nominal model the drone is told (priors b ~ N(0, σ_b²), e ~ N(0, σ_e²),
learned from the group). Two noises: u, shadowing that belongs to the *place* — a
Gaussian field with exponential correlation σ_u² exp(−|ΔP| / L), the same value where
the drone comes back — and ν, noise of the *reading* (fast fading, quantisation),
independent, variance σ_ν². Readings a metre apart under a 5 m correlation are nearly
one reading; counting them as independent is what made a tracker certain of wrong fixes.

**Segments** (:mod:`drone.segments`): each beacon's readings are summed per segment of
the drone's path (residual and Jacobian means, counts), so a segment's mean carries
σ_ν²/n of reading noise and the field's value there; between segments the field's
covariance is the kernel at their centres' distance (an orbit that comes back over the
same ground gains little, as it should). The fit is generalised least squares on the
segment means with C = K + diag(σ_ν²/n), one small matrix per beacon, inverted once per
refit (it does not depend on θ). Without a field C is diagonal, and that GLS plus the
within-segment part is weighted least squares on the readings: no segment sums.

**Noise learned from the group** (:mod:`drone.static_noise`). σ_ν² is the spread of
readings within segments, pooled over the trusted fits; σ_u² and L maximise the
restricted likelihood of their segment residuals over a grid: the paper's i.i.d. radio
comes out as σ_u² = 0 and every segment counts fully. When the field is found, σ_u² is
at least the told σ² (the scenario's ``shadowing_sigma_db`` states the shadowing; the
likelihood's value errs low because a fit absorbs part of a field). Until enough fits
are trusted, the told σ is split between the two at the first grid length (a radio told
noise-free: all to the readings, which are then independent and the start's arc places
every target). A correlation found is the place's field only if correlating by place
explains the residuals better than correlating by travel along the path, where the
drone comes back over the same ground; else it is a *drift* in time — what a group that
walks on while held still makes of the residuals — whose kernel is by travel (for a fit
made when the group stopped walking, the place must win by ``place_evidence``; for one
never seen walking, the drift must).

**The fit** is Levenberg–Marquardt every ``refit_s``; found, and re-checked every
``scan_s``, by a multi-start scan (a ring of starts round the drone at the measured
range, and the incumbent): the lowest cost wins, and the *margin* to the best start that
ended at a distinct place says how much less likely the rival basin (a mirror image
across a straight leg) is. The covariance is the inverse of the GLS normal matrix
(with the priors), times the beacon's χ²/dof when that exceeds 1 (a model that fits
worse than its noise says is less sure, never more).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drone.history import SlotHistories, thin, window
from drone.kernels import ridge_inverse
from drone.lm import RIDGE, levenberg_marquardt
from drone.segments import PathSegments
from drone.static_fit_config import StaticFitConfig
from drone.static_gls import (
    reading_wls,
    residuals,
    segment_gls,
    segment_means,
    within_segments,
)
from drone.static_noise import UNSEEN, field_on_grid, group_offset_priors, reml
from shared.radio import RadioModel

_LN10 = math.log(10.0)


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
    rivals: np.ndarray
    """(k, 2) where a fit does not, the rival basin's position (NaN otherwise)."""


class StaticFit(SlotHistories):
    """Per-slot reading histories and fits; slots are small integers of the caller."""

    def __init__(
        self, model: RadioModel, config: StaticFitConfig, capacity: int = 16, walked: bool = False
    ) -> None:
        self.model = model
        self.config = config
        self.walked = walked
        """The fit began when the group stopped walking."""
        self._told = told = max(model.shadowing_sigma_db, config.noise_floor_db) ** 2
        # A radio told noise-free has no field to split the told σ into: its readings
        # are independent from the first, and the start's arc places every target.
        split = 0.5 * told if model.shadowing_sigma_db > config.noise_floor_db else 0.0
        self.noise_var = (told - split + config.noise_floor_db**2, split)
        """(σ_ν², σ_u²): the per-reading and per-place noise variances (dB²) in use."""
        self.length_m = config.lengths[0]
        """The shadowing field's correlation length in use (m)."""
        self.model_changes = 0
        """How often the noise model changed kind (a field found or lost, its length)."""
        self.field_found = False
        """The group's residuals show a correlated field (not the prior split)."""
        self.noise_fits = 0
        """How many trusted fits the noise model in use was estimated from (0 while the
        path spans less than ``field_span_m``)."""
        self.field_seen = False
        """A correlated field was found at some estimate (it may since have been lost)."""
        self.drift_found = False
        """The residuals are correlated along the path, not by place (σ_u², L are then
        the drift's): a trend in time — a target that walks on, a radio that changes."""
        self.drifts_on = False
        """The group walked until this fit began (``walked``) and walks on: its residuals
        correlate by travel better than by place, by more than ``place_evidence``."""
        self._prior = np.array([0.0, 0.0, 1.0 / config.offset_prior_db**2,
                                1.0 / config.exponent_prior**2])  # fmt: skip
        self._path = PathSegments(config.segment_m, config.segments_max)
        self._refit_t = self._noise_t = -math.inf
        self._t = 0.0
        self._alloc(capacity, 128)

    @property
    def offset_prior_var(self) -> float:
        """The prior variance of a beacon's p_t offset in use (dB²)."""
        return float(1.0 / self._prior[2])

    # -- storage -------------------------------------------------------------------

    def _alloc(self, capacity: int, history: int) -> None:
        self._cap, self._hist = capacity, history
        self._data = np.zeros((6, capacity, history))
        """Rows x, y, z, rssi, weight, segment."""
        self._n, self._fitted = np.zeros(capacity, dtype=np.int64), np.zeros(capacity, bool)
        self._theta, self._cov = np.zeros((capacity, 4)), np.full((capacity, 4, 4), np.inf)
        self._lam, self._cost = np.full(capacity, 1e-2), np.full(capacity, np.inf)
        self._margin, self._scanned = np.zeros(capacity), np.full(capacity, -np.inf)
        self._rival = np.full((capacity, 2), np.nan)
        """The best distinct basin of the last scan (NaN: none)."""

    def _state(self) -> tuple[np.ndarray, ...]:
        return (self._n, self._theta, self._cov, self._lam, self._cost, self._fitted,
                self._margin, self._scanned, self._rival)  # fmt: skip

    def clear(self, slot: int) -> None:
        self._n[slot] = 0
        self._theta[slot] = 0.0
        self._cov[slot] = np.inf
        self._lam[slot] = 1e-2
        self._cost[slot] = np.inf
        self._fitted[slot] = False
        self._margin[slot] = 0.0
        self._scanned[slot] = -np.inf
        self._rival[slot] = np.nan

    def append(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Readings of distinct ``slots``: ``values`` is (k, 5) of t, x, y, z, rssi."""
        self._make_room(slots, self.config.history_max)
        seg, merged = self._path.add(values[:, 1:4].mean(axis=0))
        if merged:
            self._data[5] = np.floor(self._data[5] / 2.0)
        at = self._n[slots]
        self._data[0:4, slots, at] = values[:, 1:5].T
        self._data[4, slots, at] = 1.0
        self._data[5, slots, at] = float(seg)
        self._n[slots] += 1

    def _thin(self, slot: int) -> None:
        """Make room in a full history (:func:`drone.history.thin`): a group never seen
        walking forgets its readings from the highest ``forget_band_m`` of altitude
        first (the oldest first within one), one that walked the oldest (it may walk
        on). The most a reading tells of a target's place falls as 1 / z²."""
        n, worth = int(self._n[slot]), None
        if not self.walked:
            worth = -np.floor(self._data[2, slot, :n] / self.config.forget_band_m)
        self._n[slot] = thin(self._data[:, slot], n, 4, self.config.merge_max, 5, worth)

    def _window(self, slots: np.ndarray, stride: int = 1) -> tuple[np.ndarray, ...]:
        """The (k, H) histories of ``slots`` (:func:`drone.history.window`)."""
        return tuple(window(self._data, self._n, slots, 4, stride))

    # -- the fit -------------------------------------------------------------------

    def solve(self, t_s: float, slots: np.ndarray) -> StaticFitResult:
        with np.errstate(all="ignore"):
            self._t = t_s
            cfg = self.config
            if t_s - self._refit_t >= cfg.refit_s - 1e-9:
                self._refit_t = t_s
                live = slots[self._fitted[slots]]
                if len(live):
                    if t_s - self._noise_t >= cfg.noise_s - 1e-9:
                        self._noise_t = t_s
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

    def _means(self, data: tuple[np.ndarray, ...], theta: np.ndarray) -> tuple[np.ndarray, ...]:
        """:func:`drone.static_gls.segment_means` of the window ``data`` at ``theta``."""
        x, y, z, p, w, seg = data
        e, jac = residuals(self.model, theta, x, y, z, p)
        return segment_means(e, jac, w, seg, len(self._path))

    def _inverse(self, n: np.ndarray, var_nu: float, var_u: float, length: float) -> np.ndarray:
        """(k, S, S): C⁻¹ of each slot's segment means (unseen segments weigh 0)."""
        kern = self._path.kernel(var_u, length, self.drift_found)
        diag = np.where(n > 0, var_nu / np.maximum(n, 1e-300), UNSEEN)
        c = kern[None, :, :] + diag[:, :, None] * np.eye(len(kern))[None]
        return np.linalg.inv(c)

    def _pass(
        self, theta: np.ndarray, data: tuple[np.ndarray, ...], cinv: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """GLS cost (with priors), the data's χ², the normal matrix and gradient side.
        A correlated field also varies within a segment, so its readings' deviations
        from their segment's mean are not independent and only the means count; without
        one, C is diagonal and the GLS is least squares on the readings."""
        var_nu, var_u = self.noise_var
        if var_u > 0.0:
            _, mean_e, mean_j = self._means(data, theta)
            chi, a, b = segment_gls(mean_e, mean_j, cinv)
        else:
            x, y, z, p, w, _ = data
            chi, a, b = reading_wls(self.model, theta, x, y, z, p, w, var_nu)
        a += np.diag(self._prior)[None]
        b -= theta * self._prior
        cost = chi + np.einsum("ki,i,ki->k", theta, self._prior, theta)
        return cost, chi, a, b

    def _run(
        self,
        theta: np.ndarray,
        lam: np.ndarray,
        data: tuple[np.ndarray, ...],
        cinv: np.ndarray,
        steps: int,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``steps`` Levenberg–Marquardt steps from ``theta`` on the window ``data``."""
        return levenberg_marquardt(lambda t: self._pass(t, data, cinv), theta, lam, steps)

    def _weights(self, slots: np.ndarray, data: tuple[np.ndarray, ...]) -> np.ndarray:
        """C⁻¹ of ``slots`` (their whole window ``data``) under the noise model in use."""
        var_nu, var_u = self.noise_var
        if var_u <= 0.0:
            return np.zeros((len(slots), 0, 0))  # not used: C is diagonal
        n = self._means(data, self._theta[slots])[0]
        return self._inverse(n, var_nu, var_u, self.length_m)

    def _store(
        self, slots: np.ndarray, theta: np.ndarray, lam: np.ndarray, cost: np.ndarray,
        chi: np.ndarray, a: np.ndarray, cinv: np.ndarray,
    ) -> None:  # fmt: skip
        self._theta[slots] = theta
        self._lam[slots] = lam
        self._cost[slots] = cost
        if self.noise_var[1] > 0.0:
            seen = np.abs(np.diagonal(cinv, axis1=1, axis2=2)) > 1.0 / UNSEEN
            dof = np.maximum(seen.sum(axis=1) - 2.0, 1.0)
        else:
            dof = np.maximum(self._n[slots] - 2.0, 1.0)
        scale = np.maximum(chi / dof, 1.0)
        self._cov[slots] = ridge_inverse(a, RIDGE) * scale[:, None, None]

    def _refine(self, slots: np.ndarray, steps: int) -> None:
        # Each beacon's fit is its own: a chunk at a time gives the same fits (to rounding).
        chunk = self.config.refit_chunk
        for part in (slots[i : i + chunk] for i in range(0, len(slots), chunk)):
            data = self._window(part)
            cinv = self._weights(part, data)
            fit = self._run(self._theta[part], self._lam[part], data, cinv, steps)
            self._store(part, *fit, cinv)

    def _starts(self, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(k, ring + 1, 4) starts of the scan: a ring round the drone's last place at
        the ground range of the beacon's recent median reading, and the incumbent; with
        that place (k, 2) and ground range (k,)."""
        ring = self.config.scan_starts
        last = self._n[slots] - 1
        recent = np.clip(last[:, None] - np.arange(10)[None, :], 0, None)
        d3_sq = self.model.median_distance_sq(
            np.median(self._data[3, slots[:, None], recent], axis=1)
        )
        px, py, pz = (self._data[i, slots, last] for i in (0, 1, 2))
        ground = np.sqrt(np.maximum(d3_sq - pz**2, 0.25))
        angles = 2.0 * math.pi * np.arange(ring) / ring
        starts = np.zeros((len(slots), ring + 1, 4))
        starts[:, :ring, 0] = px[:, None] + ground[:, None] * np.cos(angles)[None, :]
        starts[:, :ring, 1] = py[:, None] + ground[:, None] * np.sin(angles)[None, :]
        starts[:, ring] = self._theta[slots]
        return starts, np.stack([px, py], axis=1), ground

    def _scan(self, slots: np.ndarray) -> None:
        cfg = self.config
        k, ring = len(slots), cfg.scan_starts
        rows = np.arange(k)
        starts, place, ground = self._starts(slots)
        fitted = self._fitted[slots]
        full = self._window(slots)
        cinv = self._weights(slots, full)
        # The starts run on a thinned history (every stride-th reading, weighted
        # stride times: the segment sums keep their scale); the winner on the whole.
        stride = max(1, int(self._n[slots].max()) // cfg.scan_points)
        theta, lam, cost, _, _ = self._run(
            starts.reshape(-1, 4),
            np.full(k * (ring + 1), 1e-2),
            tuple(np.repeat(d, ring + 1, axis=0) for d in self._window(slots, stride)),
            np.repeat(cinv, ring + 1, axis=0),
            cfg.scan_steps,
        )
        cost = cost.reshape(k, ring + 1)
        cost[~fitted, ring] = np.inf
        cost = np.where(np.isfinite(cost), cost, np.inf)
        best = np.argmin(cost, axis=1)
        theta3 = theta.reshape(k, ring + 1, 4)
        win0 = theta3[rows, best]
        with np.errstate(all="ignore"):
            info = ridge_inverse(self._cov[slots, 0:2, 0:2], RIDGE)
        distinct = _distinct(theta3[:, :, 0:2] - win0[:, None, 0:2], info[:, None])
        rival_cost = np.where(distinct, cost, np.inf)
        rival = np.argmin(rival_cost, axis=1)
        # The winner and the best distinct start, refined together on the whole
        # history: the winner becomes the fit; the other is a rival only if it stays a
        # distinct basin there, and the margin is of whole-history costs.
        lam2 = lam.reshape(k, ring + 1)
        both, lam_both, cost_both, chi_both, a_both = self._run(
            np.concatenate([win0, theta3[rows, rival]]),
            np.concatenate([lam2[rows, best], lam2[rows, rival]]),
            tuple(np.concatenate([d, d]) for d in full),
            np.concatenate([cinv, cinv]),
            3,
        )
        win, other = both[:k], both[k:]
        cost_win, other_cost = cost_both[:k], cost_both[k:]
        self._store(slots, win, lam_both[:k], cost_win, chi_both[:k], a_both[:k], cinv)
        still = _distinct(other[:, 0:2] - win[:, 0:2], info)
        allowed = self._within_range(other[:, 0:2], place, ground)
        open_ = np.isfinite(rival_cost[rows, rival]) & still & np.isfinite(other_cost) & allowed
        self._margin[slots] = np.where(open_, other_cost - cost_win, np.inf)
        self._rival[slots] = np.where(open_[:, None], other[:, 0:2], np.nan)
        self._fitted[slots] = np.isfinite(cost_win)
        self._scanned[slots] = self._t

    def _within_range(self, where: np.ndarray, place: np.ndarray, ground: np.ndarray) -> np.ndarray:
        """Whether a basin at ``where`` (k, 2) is where its beacon's measured ground range
        from ``place`` allows (the readings' spread and the offsets' at 2 σ, plus 1 m): a
        far basin that mimics a near target only through an extreme offset is not where
        the target can be."""
        log_sd = math.sqrt(sum(self.noise_var) + self.offset_prior_var) * _LN10
        log_sd /= 10.0 * self.model.path_loss_exponent
        out = np.hypot(where[:, 0] - place[:, 0], where[:, 1] - place[:, 1])
        return out <= ground * math.exp(2.0 * log_sd) + 1.0

    def _estimate_noise(self, slots: np.ndarray) -> None:
        """σ_ν² from the spread within segments; σ_u² and L by the likelihood of the
        trusted fits' segment residuals over a grid (see the module docstring)."""
        cfg = self.config
        good = slots[self._trusted(slots)][: cfg.noise_group_max]
        if not len(good):
            return
        x, y, z, p, w, seg = self._window(good)
        e_all, jac_all = residuals(self.model, self._theta[good], x, y, z, p)
        n, e, jac = segment_means(e_all, jac_all, w, seg, len(self._path))
        a_in, _, within = within_segments(e_all, jac_all, w, n, e, jac)
        # An entry of w merged readings has variance σ_ν²/w, so Σ w (e − mean)² has the
        # expectation (entries − segments seen) σ_ν².
        entries = (w > 0).sum(axis=1) - (n > 0).sum(axis=1)
        floor = cfg.noise_floor_db**2
        var_nu = float(within.sum()) / max(float(entries.sum()), 1.0) + floor
        seen = n > 0
        mean_sq = float((e[seen] ** 2).mean()) if seen.any() else self._told
        fixed = a_in / var_nu + np.diag(self._prior)[None]

        def cost(var_u: float, length: float, along: bool) -> float:
            return reml(self._path.kernel(var_u, length, along), n, e, jac, fixed, var_nu)

        bias = cfg.place_evidence if self.walked else -cfg.place_evidence
        var_u, length, along, margin = field_on_grid(
            cost, mean_sq, cfg.lengths, self.length_m, self._told, cfg.field_evidence, bias
        )
        kind = (var_u > 0.0, length if var_u > 0.0 else 0.0, along)
        used = self.noise_var[1] > 0.0
        self.model_changes += kind != (used, self.length_m if used else 0.0, self.drift_found)
        self.noise_var = (var_nu, var_u)
        self.length_m = length
        self.drift_found = var_u > 0.0 and along
        self.field_found = var_u > 0.0 and not along
        self.noise_fits = len(good) if self._path.travel_m >= cfg.field_span_m else 0
        self.field_seen |= self.field_found
        self.drifts_on = self.walked and margin > cfg.place_evidence

    def _group_prior(self, slots: np.ndarray) -> None:
        """The offsets' prior from the group itself (:func:`drone.static_noise.
        group_offset_priors`): the wide one until enough fits have learned their own."""
        sure = self._fitted[slots] & (self._margin[slots] >= self.config.margin_min)
        self._prior[2:] = group_offset_priors(
            self._theta[slots], self._cov[slots], sure, self.config
        )

    def _trusted(self, slots: np.ndarray) -> np.ndarray:
        cov = self._cov[slots]
        ok = np.isfinite(cov[:, 0, 0]) & np.isfinite(cov[:, 1, 1])
        return self._fitted[slots] & ok & (self._margin[slots] >= self.config.margin_min)

    def _result(self, slots: np.ndarray) -> StaticFitResult:
        fitted = self._fitted[slots]
        positions = np.where(fitted[:, None], self._theta[slots, 0:2], np.nan)
        cov = np.where(fitted[:, None, None], self._cov[slots, 0:2, 0:2], np.inf)
        offsets = np.stack([self._theta[slots, 2], np.sqrt(np.abs(self._cov[slots, 2, 2]))], axis=1)
        trusted = self._trusted(slots)
        rivals = np.where(trusted[:, None], np.nan, self._rival[slots])
        return StaticFitResult(positions, cov, offsets, trusted, rivals)


def _distinct(gap: np.ndarray, info: np.ndarray) -> np.ndarray:
    """Whether a basin ``gap`` (…, 2) from the winner is another one: a metre or more away
    and far in the winner's own units ``info`` (…, 2, 2) — 5 σ: a start that stopped short
    on the winner's slope costs at least 25 more."""
    far = np.einsum("...i,...ij,...j->...", gap, info, gap)
    return (np.hypot(gap[..., 0], gap[..., 1]) > 1.0) & ~(far <= 25.0)
