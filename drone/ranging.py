"""Per-beacon range filtering: RSSI → 2D range d and range rate ḋ.

Each sample is inverted to a 3D range with the radio model (eq. 4 inverted, its
log-normal bias handled in :mod:`shared.radio`), projected to the 2D range at the
drone's known altitude (eq. 5), and fed to a constant-velocity Kalman filter (filterpy)
whose state is [d, ḋ]. The law (6) needs ḋ, and differentiating a noisy range is
useless; the filter gives both, predicted to any later control time.

Noise: the measurement noise comes from the shadowing σ (dB): a log-normal range has a
relative spread σ·ln10/(10ε), which eq. (5) stretches by D/d; a small floor keeps the
noise-free case well posed. The process noise is a white acceleration of the range of
about v̄·ū (the fastest the range rate of a turning robot changes), so that noise-free
tracking lags little.

Bad samples never raise: :meth:`RangeBank.observe` returns the reason a sample was
dropped (``rssi/stale``, ``beacon/overflow``) and counts it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from filterpy.kalman import KalmanFilter

from shared.radio import RadioError, RadioModel
from shared.scenario import DroneConfig, RadioConfig

_H = np.array([[1.0, 0.0]])
_MIN_GROUND_RANGE_M = 0.5
"""Below this 2D range the D/d stretch of the noise is capped (it diverges at d = 0)."""


class Range(NamedTuple):
    """A beacon's filtered 2D range (m), range rate (m/s) and the variance of d (m²)."""

    d: float
    rate: float
    var: float


@dataclass(frozen=True)
class RangeFilterConfig:
    sigma_db: float = 0.0
    path_loss_exponent: float = 2.0
    floor_m: float = 0.001
    """Standard deviation floor of a 2D range measurement (m)."""
    accel_sigma: float = 0.5
    """Standard deviation of the range's white acceleration (m/s²)."""
    rate_sigma0: float = 1.0
    """Initial standard deviation of ḋ (m/s)."""

    @classmethod
    def from_config(cls, radio: RadioConfig, drone: DroneConfig) -> RangeFilterConfig:
        return cls(
            sigma_db=radio.shadowing_sigma_db,
            path_loss_exponent=radio.path_loss_exponent,
            accel_sigma=drone.v_max * drone.u_max,
            rate_sigma0=2.0 * drone.v_max,
        )

    def variance(self, distance_3d: float, ground: float) -> float:
        """Variance of the 2D range measured as ``ground`` from a 3D range."""
        relative = self.sigma_db * math.log(10.0) / (10.0 * self.path_loss_exponent)
        stretch = distance_3d / max(ground, _MIN_GROUND_RANGE_M)
        sigma = relative * distance_3d * stretch
        return sigma * sigma + self.floor_m * self.floor_m


class RangeFilter:
    """Constant-velocity Kalman filter of one beacon's 2D range."""

    def __init__(self, config: RangeFilterConfig, t_s: float, ground: float, var: float) -> None:
        self._config = config
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x = np.array([ground, 0.0])
        kf.P = np.diag([var, config.rate_sigma0**2])
        kf.H = _H
        self._kf = kf
        self.t_s = t_s
        self.samples = 1
        self._q_dt = -1.0
        self._q = np.zeros((2, 2))

    def _process_noise(self, dt: float) -> np.ndarray:
        if dt != self._q_dt:  # the period rarely changes: cache Q
            q = self._config.accel_sigma**2
            self._q = q * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]])
            self._q_dt = dt
        return self._q

    def update(self, t_s: float, ground: float, var: float) -> None:
        dt = t_s - self.t_s
        if dt > 0.0:
            self._kf.predict(F=np.array([[1.0, dt], [0.0, 1.0]]), Q=self._process_noise(dt))
        self._kf.update(ground, R=var)
        self.t_s = t_s
        self.samples += 1

    def at(self, t_s: float) -> Range:
        """(d, ḋ, var d) predicted to ``t_s`` (no earlier than the last sample); d ≥ 0."""
        x, p = self._kf.x, self._kf.P
        d, rate, var = float(x[0]), float(x[1]), float(p[0, 0])
        ahead = t_s - self.t_s
        if ahead > 0.0:
            d += rate * ahead
            var += ahead * (2.0 * float(p[0, 1]) + ahead * float(p[1, 1]))
        return Range(max(d, 0.0), rate, var)


class RangeBank:
    """One :class:`RangeFilter` per beacon heard, at most ``max_beacons`` of them."""

    def __init__(self, model: RadioModel, config: RangeFilterConfig, max_beacons: int) -> None:
        self._model = model
        self._config = config
        self.max_beacons = max_beacons
        self._filters: dict[str, RangeFilter] = {}

    def observe(self, beacon: str, rssi_dbm: float, t_s: float, altitude_m: float) -> str | None:
        """Fold in one sample taken at ``t_s``; the reason it was dropped, or None."""
        flt = self._filters.get(beacon)
        if flt is None and len(self._filters) >= self.max_beacons:
            return "beacon/overflow"
        if flt is not None and t_s < flt.t_s:
            return "rssi/stale"
        try:
            distance_3d = self._model.distance_3d_m(rssi_dbm)
            ground = self._model.ground_range_m(distance_3d, altitude_m)
        except RadioError:
            return "rssi/range"
        var = self._config.variance(distance_3d, ground)
        if flt is None:
            self._filters[beacon] = RangeFilter(self._config, t_s, ground, var)
        else:
            flt.update(t_s, ground, var)
        return None

    def forget(self, beacon: str) -> None:
        self._filters.pop(beacon, None)

    def __len__(self) -> int:
        return len(self._filters)

    def __contains__(self, beacon: object) -> bool:
        return beacon in self._filters

    def beacons(self) -> Iterator[str]:
        return iter(self._filters)

    def ranges(self, t_s: float) -> dict[str, Range]:
        """Every beacon's range predicted to ``t_s``, in the order first heard."""
        return {b: f.at(t_s) for b, f in self._filters.items()}
