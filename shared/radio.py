"""The radio model of the paper: log-distance path loss with log-normal shadowing.

Forward, eq. (4): the RSSI (dBm) the drone's radio measures from a beacon at 3D distance
``D`` metres is

    p = p_t − 10 ε log10(D) + ν,     ν ~ N(0, σ²) dB,

with ``p_t`` the RSSI at 1 m, ``ε`` the path-loss exponent and ``σ`` the shadowing
deviation. Distances below :data:`MIN_DISTANCE_M` are clamped to it (the model has a pole
at 0).

Inverse: ``D̂ = 10^((p_t − p)/(10 ε))``. Because ν enters in the log domain,
``ln D̂ = ln D − s·Z`` with ``Z ~ N(0, 1)`` and ``s = σ ln 10 / (10 ε)``: D̂ is log-normal,
**median-unbiased** (its median is D) but **mean-biased**, ``E[D̂] = D·exp(s²/2)``
(for σ = 4 dB, ε = 2: s = 0.46, +11 %). Two corrections are offered:

- ``unbiased="median"``: D̂ itself, the maximum-likelihood and median-unbiased value;
- ``unbiased="mean"``: ``D̂·exp(−s²/2)``, whose mean is D (std ``D·sqrt(exp(s²) − 1)``).

:meth:`RadioModel.squared_distance_3d_m2` gives ``D̂²·exp(−2 s²)``, whose mean is D², for
estimators linear in D² (the least-squares fix ``|p − s|² = d²``).

**Which the drone should use.** A filter that averages ranges in metres (a Kalman filter
on d and ḋ fed one reading at a time) converges to the mean of what it is fed, so it must
be fed the mean-unbiased range — the default here. The alternative, equally valid, is to
average in the dB domain (where the noise is Gaussian and unbiased) and invert the
averaged RSSI with ``"median"``: the inverse of the mean RSSI tends to D itself. Never
average median-unbiased ranges: the average tends to ``D·exp(s²/2)``. With σ = 0 the two
agree.

Eq. (5): the 2D range from the drone's ground projection is ``d = sqrt(max(D² − z², 0))``
at the known altitude z. A noisy ``D̂ < z`` gives d = 0; a mean-unbiased d near 0 is not
possible from one reading, which is why the drone filters ranges over time.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Literal

import numpy as np

from shared.errors import RangecoverError
from shared.scenario import RadioConfig

MIN_DISTANCE_M = 0.01
"""Distances below this are clamped to it in eq. (4)."""

RSSI_MIN_DBM = -200.0
RSSI_MAX_DBM = 50.0
"""Readings outside ``[RSSI_MIN_DBM, RSSI_MAX_DBM]`` are rejected (as in ``RssiSample``)."""

MAX_DISTANCE_M = 1e7
"""Distances and altitudes above this are rejected (as in the message bounds)."""

Unbiased = Literal["median", "mean"]


class RadioError(RangecoverError, ValueError):
    """A radio-model parameter or input is not a finite number in its range."""

    def __init__(self, what: str, value: object, rule: str) -> None:
        self.what = what
        self.value = value
        self.rule = rule
        super().__init__(f"radio model: {what} = {value!r}: {rule}")


@dataclass(frozen=True)
class RadioModel:
    """Eq. (4) with its inverse and eq. (5); parameters as in the ``[radio]`` table."""

    tx_power_dbm: float = -40.0
    """p_t: the RSSI at 1 m (dBm)."""
    path_loss_exponent: float = 2.0
    """ε: the slope of the path loss (10 ε dB per decade of distance)."""
    shadowing_sigma_db: float = 0.0
    """σ: standard deviation of the shadowing ν (dB)."""

    def __post_init__(self) -> None:
        _finite("tx_power_dbm", self.tx_power_dbm)
        _finite("path_loss_exponent", self.path_loss_exponent)
        if self.path_loss_exponent <= 0:
            raise RadioError("path_loss_exponent", self.path_loss_exponent, "must be > 0")
        _finite("shadowing_sigma_db", self.shadowing_sigma_db)
        if self.shadowing_sigma_db < 0:
            raise RadioError("shadowing_sigma_db", self.shadowing_sigma_db, "must be >= 0")

    @classmethod
    def from_config(cls, config: RadioConfig) -> RadioModel:
        """The model of a scenario's ``[radio]`` table."""
        return cls(
            tx_power_dbm=config.tx_power_dbm,
            path_loss_exponent=config.path_loss_exponent,
            shadowing_sigma_db=config.shadowing_sigma_db,
        )

    @property
    def log_sigma(self) -> float:
        """s = σ ln 10 / (10 ε): the standard deviation of ln D̂."""
        return self.shadowing_sigma_db * math.log(10.0) / (10.0 * self.path_loss_exponent)

    @property
    def mean_bias_factor(self) -> float:
        """E[D̂] / D = exp(s²/2) for the plain (median-unbiased) inverse D̂."""
        s = self.log_sigma
        return math.exp(0.5 * s * s)

    def rssi_dbm(self, distance_3d_m: float, rng: np.random.Generator | None = None) -> float:
        """Eq. (4): the RSSI at 3D distance ``distance_3d_m`` (clamped to >= 0.01 m), plus
        shadowing drawn from ``rng`` when it is given and σ > 0."""
        d = _distance("distance_3d_m", distance_3d_m)
        p = self.tx_power_dbm - 10.0 * self.path_loss_exponent * math.log10(max(d, MIN_DISTANCE_M))
        if rng is not None and self.shadowing_sigma_db > 0:
            p += float(rng.normal(0.0, self.shadowing_sigma_db))
        return p

    def median_distance_3d_m(self, rssi_dbm: float) -> float:
        """D̂ = 10^((p_t − p)/(10 ε)): the median-unbiased (and ML) 3D range."""
        p = _rssi(rssi_dbm)
        return 10.0 ** ((self.tx_power_dbm - p) / (10.0 * self.path_loss_exponent))

    def median_distance_sq(self, rssi_dbm: np.ndarray) -> np.ndarray:
        """D̂² for an array of readings (unchecked; numpy-friendly)."""
        return np.power(10.0, (self.tx_power_dbm - rssi_dbm) / (5.0 * self.path_loss_exponent))

    def mean_rssi(self, distance_sq_3d: np.ndarray) -> np.ndarray:
        """Eq. (4) without noise for an array of squared 3D distances (unchecked,
        floored at MIN_DISTANCE_M²)."""
        floor = MIN_DISTANCE_M * MIN_DISTANCE_M
        return self.tx_power_dbm - 5.0 * self.path_loss_exponent * np.log10(
            np.maximum(distance_sq_3d, floor)
        )

    def distance_3d_m(self, rssi_dbm: float, unbiased: Unbiased = "mean") -> float:
        """Inverse of eq. (4): the 3D range of one reading (see the module docstring).

        ``unbiased="mean"`` (default) returns ``D̂·exp(−s²/2)``, whose expectation is the
        true distance: the value to feed a filter that averages ranges. ``"median"``
        returns D̂, whose median is the true distance. Raises :class:`RadioError` for a
        reading that is not a finite number in [-200, 50] dBm.
        """
        d = self.median_distance_3d_m(rssi_dbm)
        if unbiased == "median":
            return d
        if unbiased == "mean":
            return d / self.mean_bias_factor
        raise RadioError("unbiased", unbiased, "must be 'median' or 'mean'")

    def squared_distance_3d_m2(self, rssi_dbm: float) -> float:
        """``D̂²·exp(−2 s²)``: a mean-unbiased estimate of D² from one reading."""
        d = self.median_distance_3d_m(rssi_dbm)
        s = self.log_sigma
        return d * d * math.exp(-2.0 * s * s)

    def distance_std_m(self, distance_3d_m: float) -> float:
        """The standard deviation of the mean-unbiased range at true range D:
        ``D·sqrt(exp(s²) − 1)`` (≈ D·s for small s); for a filter's measurement noise."""
        d = _distance("distance_3d_m", distance_3d_m)
        s = self.log_sigma
        return d * math.sqrt(math.expm1(s * s))

    @staticmethod
    def ground_range_m(distance_3d_m: float, altitude_m: float) -> float:
        """Eq. (5): the 2D range from the drone's ground projection,
        ``sqrt(max(D² − z², 0))``."""
        d = _distance("distance_3d_m", distance_3d_m)
        z = _distance("altitude_m", altitude_m)
        return math.sqrt(max(d * d - z * z, 0.0))


def _finite(what: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise RadioError(what, value, "must be a number")
    if not math.isfinite(value):
        raise RadioError(what, value, "must be finite")


def _rssi(value: float) -> float:
    _finite("rssi_dbm", value)
    if not RSSI_MIN_DBM <= value <= RSSI_MAX_DBM:
        raise RadioError("rssi_dbm", value, f"must be in [{RSSI_MIN_DBM}, {RSSI_MAX_DBM}] dBm")
    return float(value)


def _distance(what: str, value: float) -> float:
    _finite(what, value)
    if not 0.0 <= value <= MAX_DISTANCE_M:
        raise RadioError(what, value, f"must be in [0, {MAX_DISTANCE_M:g}] m")
    return float(value)
