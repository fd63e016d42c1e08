"""The simulated radio channel of one beacon: eq. (4) and what a field radio adds to it.

The paper's channel is eq. (4) with i.i.d. log-normal shadowing. A field radio differs
in every part, and each part is a ``[radio]`` key (``preset = "field"`` sets them all):

- **its own transmitter**: the true p_t of each beacon is drawn uniformly within
  ±``tx_offset_db`` of the nominal one, its true ε within ±``path_loss_exponent_spread``;
- **shadowing that is a place, not a draw**: with ``shadowing_decorrelation_m`` L > 0 the
  shadowing is a zero-mean Gaussian random field over the drone's position (x, y, z)
  with the exponential correlation of Gudmundson's model, ρ(Δ) = exp(−|Δ| / L), and
  standard deviation ``shadowing_sigma_db`` — the drone that comes back to a place reads
  the same value there, and one that climbs L decorrelates as one that flies L. The
  field is a sum of ``features`` random Fourier features: for ρ(Δ) = exp(−|Δ|/L) in 3D
  the spectral density is the trivariate Cauchy law scaled by 1/L, so
  f(x) = σ √(2/N) Σₖ cos(ωₖ·x + φₖ) with ωₖ = gₖ / (|tₖ| L), gₖ ~ N(0, I₃),
  tₖ ~ N(0, 1), φₖ ~ U(0, 2π) has exactly that covariance in expectation and is nearly
  Gaussian for N in the hundreds; with L = 0 each reading draws its own shadowing
  (the paper);
- **fast fading**, Rician with factor K = ``fading_k_db`` (none at inf), independent per
  reading: the power gain |h|², h = √(K/(K+1)) + CN(0, 1/(K+1)), in dB;
- **what the radio reports**: lost with probability ``loss_rate``, not heard below
  ``sensitivity_dbm``, rounded to multiples of ``quantization_db``.

Every draw is seeded: the constants of a beacon (offsets, field) from
``[seed, index, 0xC4A1]``, per-reading fading and loss from ``[seed, index, 0xFADE]``, and
the i.i.d. shadowing from the caller's generator (``[seed, index]`` in ``simulate`` and in
the beacon processes), exactly as with the paper's channel, so a paper-preset scenario
gives the numbers it always gave.
"""

from __future__ import annotations

import math

import numpy as np

from shared.radio import MAX_DISTANCE_M, RadioModel
from shared.scenario import RadioConfig

FIELD_FEATURES = 256
"""Random Fourier features per beacon's shadowing field."""

_CONSTANTS = 0xC4A1
_PER_READING = 0xFADE


class ShadowingField:
    """A seeded Gaussian random field over space with exponential correlation."""

    def __init__(
        self, sigma_db: float, decorrelation_m: float, rng: np.random.Generator, features: int
    ) -> None:
        self.sigma_db = float(sigma_db)
        self.decorrelation_m = float(decorrelation_m)
        g = rng.standard_normal((features, 3))
        t = np.abs(rng.standard_normal(features))
        self._omega = g / (np.maximum(t, 1e-12) * self.decorrelation_m)[:, None]
        self._phase = rng.uniform(0.0, 2.0 * math.pi, features)
        self._amplitude = self.sigma_db * math.sqrt(2.0 / features)

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        """The field at ``xyz`` ((3,) or (n, 3) metres): dB, one value per point."""
        points = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
        values = self._amplitude * np.cos(points @ self._omega.T + self._phase).sum(axis=1)
        return values if np.ndim(xyz) > 1 else values[:1]


class BeaconChannel:
    """The link of one beacon to the drone's radio (see the module docstring)."""

    def __init__(
        self, config: RadioConfig, seed: int, index: int, features: int = FIELD_FEATURES
    ) -> None:
        self.config = config
        constants = np.random.default_rng([seed, index, _CONSTANTS])
        self._draws = np.random.default_rng([seed, index, _PER_READING])
        tx = config.tx_power_dbm
        eps = config.path_loss_exponent
        if config.tx_offset_db > 0:
            tx += float(constants.uniform(-config.tx_offset_db, config.tx_offset_db))
        if config.path_loss_exponent_spread > 0:
            spread = config.path_loss_exponent_spread
            eps += float(constants.uniform(-spread, spread))
        correlated = config.shadowing_decorrelation_m > 0 and config.shadowing_sigma_db > 0
        self.field: ShadowingField | None = None
        if correlated:
            self.field = ShadowingField(
                config.shadowing_sigma_db, config.shadowing_decorrelation_m, constants, features
            )
        self.model = RadioModel(
            tx_power_dbm=tx,
            path_loss_exponent=eps,
            shadowing_sigma_db=0.0 if correlated else config.shadowing_sigma_db,
        )
        """The beacon's true eq. (4) (its own p_t and ε); its σ is the i.i.d. part only."""
        self._k = math.inf if math.isinf(config.fading_k_db) else 10.0 ** (config.fading_k_db / 10)

    @property
    def tx_offset_db(self) -> float:
        return self.model.tx_power_dbm - self.config.tx_power_dbm

    def fading_db(self) -> float:
        """One Rician power gain in dB (0 without fading)."""
        if math.isinf(self._k):
            return 0.0
        k = self._k
        re, im = self._draws.standard_normal(2) * math.sqrt(0.5 / (k + 1.0))
        power = (math.sqrt(k / (k + 1.0)) + re) ** 2 + im * im
        return 10.0 * math.log10(max(power, 1e-30))

    def read(
        self,
        drone_xyz: tuple[float, float, float],
        beacon_xy: tuple[float, float],
        rng: np.random.Generator | None,
    ) -> float | None:
        """The value the drone's radio reports, or ``None`` if the reading is lost (the
        caller applies ``sensitivity_dbm``). ``rng`` draws the i.i.d. shadowing (unused
        with a spatial field)."""
        cfg = self.config
        x, y, z = drone_xyz
        bx, by = beacon_xy
        distance = math.sqrt((x - bx) ** 2 + (y - by) ** 2 + z * z)
        rssi = self.model.rssi_dbm(min(distance, MAX_DISTANCE_M), rng)
        if self.field is not None:
            rssi += float(self.field(np.array([x, y, z]))[0])
        rssi += self.fading_db()
        if cfg.loss_rate > 0 and self._draws.random() < cfg.loss_rate:
            return None
        if cfg.quantization_db > 0:
            rssi = cfg.quantization_db * round(rssi / cfg.quantization_db)
        return rssi
