"""The radio model: eq. (4) forward and inverse, the log-normal bias, eq. (5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shared.errors import RangecoverError
from shared.radio import MIN_DISTANCE_M, RSSI_MAX_DBM, RSSI_MIN_DBM, RadioError, RadioModel
from shared.scenario import RadioConfig

pytestmark = pytest.mark.pure

distances = st.floats(MIN_DISTANCE_M, 1e5)
powers = st.floats(-100.0, 0.0)
exponents = st.floats(1.0, 6.0)


@settings(max_examples=300, deadline=None)
@given(distances, powers, exponents)
def test_inverse_of_forward_is_identity_without_noise(d: float, pt: float, eps: float) -> None:
    model = RadioModel(tx_power_dbm=pt, path_loss_exponent=eps)
    p = model.rssi_dbm(d)
    assume(RSSI_MIN_DBM <= p <= RSSI_MAX_DBM)  # a reading out of range has no inverse
    assert model.distance_3d_m(p) == pytest.approx(d, rel=1e-9)
    assert model.distance_3d_m(p, unbiased="median") == pytest.approx(d, rel=1e-9)
    assert model.squared_distance_3d_m2(p) == pytest.approx(d * d, rel=1e-9)


@settings(max_examples=100, deadline=None)
@given(distances, st.floats(0.5, 10.0))
def test_without_rng_the_forward_model_is_noise_free(d: float, sigma: float) -> None:
    model = RadioModel(shadowing_sigma_db=sigma)
    p = model.rssi_dbm(d)
    assert p == RadioModel().rssi_dbm(d)
    assert model.distance_3d_m(p, unbiased="median") == pytest.approx(d, rel=1e-9)
    assert model.distance_3d_m(p, unbiased="mean") == pytest.approx(
        d / model.mean_bias_factor, rel=1e-9
    )


def test_eq4_values() -> None:
    model = RadioModel(tx_power_dbm=-40.0, path_loss_exponent=2.0)
    assert model.rssi_dbm(1.0) == -40.0
    assert model.rssi_dbm(10.0) == pytest.approx(-60.0)
    assert model.rssi_dbm(100.0) == pytest.approx(-80.0)
    # Clamped at 1 cm: the model has a pole at 0.
    assert model.rssi_dbm(0.0) == model.rssi_dbm(MIN_DISTANCE_M) == pytest.approx(0.0)


def test_from_config() -> None:
    model = RadioModel.from_config(
        RadioConfig(tx_power_dbm=-45.0, path_loss_exponent=2.5, shadowing_sigma_db=3.0)
    )
    assert model == RadioModel(-45.0, 2.5, 3.0)
    assert model.log_sigma == pytest.approx(3.0 * math.log(10) / 25.0)


def test_shadowing_is_seeded_and_has_the_stated_spread() -> None:
    model = RadioModel(shadowing_sigma_db=4.0)
    a = [model.rssi_dbm(7.0, np.random.default_rng(3)) for _ in range(3)]
    assert len(set(a)) == 1  # same seed, same draw
    rng = np.random.default_rng(4)
    draws = np.array([model.rssi_dbm(7.0, rng) for _ in range(20_000)])
    assert len(set(draws.tolist())) == draws.size
    clean = model.rssi_dbm(7.0)
    se = 4.0 / math.sqrt(draws.size)
    assert abs(draws.mean() - clean) < 5 * se
    assert draws.std() == pytest.approx(4.0, rel=0.03)


@pytest.mark.parametrize(("sigma", "eps", "d"), [(4.0, 2.0, 10.0), (8.0, 3.0, 25.0)])
def test_bias_correction_by_monte_carlo(sigma: float, eps: float, d: float) -> None:
    model = RadioModel(tx_power_dbm=-40.0, path_loss_exponent=eps, shadowing_sigma_db=sigma)
    rng = np.random.default_rng(20221)
    n = 40_000
    rssi = [model.rssi_dbm(d, rng) for _ in range(n)]
    mean_unbiased = np.array([model.distance_3d_m(p, unbiased="mean") for p in rssi])
    median_unbiased = np.array([model.distance_3d_m(p, unbiased="median") for p in rssi])
    squared = np.array([model.squared_distance_3d_m2(p) for p in rssi])

    # The corrected estimate's mean is the truth, within 5 standard errors; its spread is
    # the stated one.
    std = model.distance_std_m(d)
    assert mean_unbiased.std() == pytest.approx(std, rel=0.05)
    assert abs(mean_unbiased.mean() - d) < 5 * std / math.sqrt(n)
    # The plain inverse is biased in the mean by exp(s²/2), and that bias is far outside
    # the same bound ...
    assert median_unbiased.mean() == pytest.approx(d * model.mean_bias_factor, rel=0.02)
    assert abs(median_unbiased.mean() - d) > 20 * std / math.sqrt(n)
    # ... but unbiased in the median: half the estimates fall below the truth.
    assert abs((median_unbiased < d).mean() - 0.5) < 5 * 0.5 / math.sqrt(n)
    # D² estimate for least squares: its mean is D².
    assert abs(squared.mean() - d * d) < 5 * squared.std() / math.sqrt(n)


def test_bias_factor_values() -> None:
    assert RadioModel(shadowing_sigma_db=0.0).mean_bias_factor == 1.0
    s = 4.0 * math.log(10) / 20.0
    assert RadioModel(shadowing_sigma_db=4.0).mean_bias_factor == pytest.approx(math.exp(s * s / 2))
    assert RadioModel().distance_std_m(10.0) == 0.0


def test_eq5_projection() -> None:
    assert RadioModel.ground_range_m(5.0, 3.0) == pytest.approx(4.0)
    assert RadioModel.ground_range_m(5.0, 0.0) == 5.0
    assert RadioModel.ground_range_m(5.0, 5.0) == 0.0
    # A (noisy) range shorter than the altitude projects to 0, never NaN.
    assert RadioModel.ground_range_m(2.0, 5.0) == 0.0
    assert RadioModel().ground_range_m(13.0, 12.0) == pytest.approx(5.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1e4), st.floats(0.0, 100.0))
def test_eq5_inverts_the_3d_distance(d2: float, z: float) -> None:
    assert RadioModel.ground_range_m(math.hypot(d2, z), z) == pytest.approx(
        d2, rel=1e-6, abs=1e-6 * (1 + z)
    )


@pytest.mark.parametrize("rssi", [math.nan, math.inf, -math.inf, -200.5, 50.5, "−60", None])
def test_bad_rssi_raises_a_clear_error(rssi: object) -> None:
    with pytest.raises(RadioError, match="rssi_dbm") as info:
        RadioModel().distance_3d_m(rssi)  # type: ignore[arg-type]
    assert isinstance(info.value, RangecoverError)
    assert isinstance(info.value, ValueError)


def test_bad_distance_and_altitude_raise() -> None:
    model = RadioModel()
    for bad in (math.nan, -1.0, math.inf, 1e8):
        with pytest.raises(RadioError, match="distance_3d_m"):
            model.rssi_dbm(bad)
        with pytest.raises(RadioError, match="distance_3d_m"):
            model.ground_range_m(bad, 1.0)
        with pytest.raises(RadioError, match="altitude_m"):
            model.ground_range_m(1.0, bad)


def test_bad_estimator_name_raises() -> None:
    with pytest.raises(RadioError, match="unbiased = 'average'"):
        RadioModel().distance_3d_m(-60.0, unbiased="average")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"path_loss_exponent": 0.0}, "path_loss_exponent"),
        ({"path_loss_exponent": math.nan}, "path_loss_exponent"),
        ({"shadowing_sigma_db": -1.0}, "shadowing_sigma_db"),
        ({"tx_power_dbm": math.inf}, "tx_power_dbm"),
        ({"tx_power_dbm": True}, "tx_power_dbm"),
    ],
)
def test_bad_parameters_raise(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(RadioError, match=field):
        RadioModel(**kwargs)


def test_numpy_scalars_are_accepted() -> None:
    model = RadioModel()
    assert model.distance_3d_m(np.float32(-60.0)) == pytest.approx(10.0)  # type: ignore[arg-type]
    assert model.rssi_dbm(np.float64(10.0)) == pytest.approx(-60.0)
