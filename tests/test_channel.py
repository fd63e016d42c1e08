"""The simulated field channel (shared.channel): its statistics, as property tests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from msgspec.structs import replace

from beacon.motion import Static
from beacon.rssi_source import SimulatedRssi
from shared.channel import BeaconChannel, ShadowingField
from shared.errors import ScenarioError
from shared.radio import RadioModel
from shared.scenario import RADIO_PRESETS, RadioConfig, parse_scenario

pytestmark = pytest.mark.pure

FIELD = replace(RadioConfig(), preset="field", **RADIO_PRESETS["field"])


def _fields(sigma: float, length: float, count: int) -> list[ShadowingField]:
    return [ShadowingField(sigma, length, np.random.default_rng([7, i]), 256) for i in range(count)]


@pytest.mark.parametrize("length", [2.0, 5.0, 10.0])
def test_the_field_has_the_stated_deviation_and_exponential_correlation(length: float) -> None:
    fields = _fields(3.0, length, 600)
    origin = np.array([[1.0, 2.0, 5.0]])
    direction = np.array([math.cos(0.7), math.sin(0.7) * 0.6, math.sin(0.7) * 0.8])
    at0 = np.array([f(origin)[0] for f in fields])
    assert np.std(at0) == pytest.approx(3.0, rel=0.1)
    for lag, tol in ((0.5 * length, 0.08), (length, 0.08), (3.0 * length, 0.08)):
        other = np.array([f(origin + lag * direction)[0] for f in fields])
        rho = float(np.corrcoef(at0, other)[0, 1])
        assert rho == pytest.approx(math.exp(-lag / length), abs=tol), lag


def test_the_field_is_a_place_the_same_value_on_revisit() -> None:
    channel = BeaconChannel(
        replace(FIELD, fading_k_db=math.inf, loss_rate=0.0, quantization_db=0.0), 3, 2
    )
    path = [(0.0, 0.0, 5.0), (4.0, 1.0, 5.0), (0.0, 0.0, 9.0), (0.0, 0.0, 5.0)]
    values = [channel.read(p, (5.0, 5.0), None) for p in path]
    assert values[0] == values[3]
    assert len({values[0], values[1], values[2]}) == 3


@given(
    seed=st.integers(0, 2**31),
    index=st.integers(0, 500),
    offset=st.floats(0.0, 10.0),
    spread=st.floats(0.0, 1.5),
)
def test_each_beacon_draws_its_offsets_within_the_bounds(
    seed: int, index: int, offset: float, spread: float
) -> None:
    config = replace(RadioConfig(), tx_offset_db=offset, path_loss_exponent_spread=spread)
    channel = BeaconChannel(config, seed, index, features=8)
    assert abs(channel.model.tx_power_dbm - config.tx_power_dbm) <= offset
    assert abs(channel.model.path_loss_exponent - config.path_loss_exponent) <= spread
    again = BeaconChannel(config, seed, index, features=8)
    assert again.model == channel.model


def test_offsets_differ_between_beacons_and_span_the_range() -> None:
    offsets = [BeaconChannel(FIELD, 1, i, features=8).tx_offset_db for i in range(400)]
    assert min(offsets) < -2.7 and max(offsets) > 2.7
    assert np.std(offsets) == pytest.approx(3.0 / math.sqrt(3.0), rel=0.1)


@given(seed=st.integers(0, 2**31), q=st.sampled_from([0.5, 1.0, 2.0]))
def test_readings_are_quantised(seed: int, q: float) -> None:
    channel = BeaconChannel(replace(FIELD, quantization_db=q, loss_rate=0.0), seed, 0, 16)
    rng = np.random.default_rng(seed)
    for k in range(20):
        value = channel.read((0.3 * k, 1.0, 5.0), (3.0, 4.0), rng)
        assert value is not None
        assert value / q == pytest.approx(round(value / q), abs=1e-9)


def test_the_loss_rate_is_the_share_lost() -> None:
    config = replace(RadioConfig(), loss_rate=0.1)
    source = SimulatedRssi.for_beacon(config, 5, 0, Static((3.0, 3.0)), lambda: (0.0, 0.0, 5.0))
    n = 20_000
    heard = sum(source.read(0.1 * k) is not None for k in range(n))
    lost = n - heard
    # binomial(n, 0.1): sd 42; 5 sd either side
    assert abs(lost - 0.1 * n) < 5 * math.sqrt(n * 0.1 * 0.9)
    assert source.dropped["lost"] == lost


def test_rician_fading_keeps_the_mean_power_and_spreads_as_k_says() -> None:
    config = replace(RadioConfig(), fading_k_db=6.0)
    channel = BeaconChannel(config, 1, 0, 8)
    gains = np.array([channel.fading_db() for _ in range(40_000)])
    assert np.mean(10 ** (gains / 10)) == pytest.approx(1.0, abs=0.02)
    strong = BeaconChannel(replace(config, fading_k_db=20.0), 1, 0, 8)
    strong_gains = np.array([strong.fading_db() for _ in range(40_000)])
    assert np.std(strong_gains) < 0.5 * np.std(gains)


def test_readings_below_the_sensitivity_are_not_heard() -> None:
    config = replace(RadioConfig(), sensitivity_dbm=-60.0)
    far = SimulatedRssi.for_beacon(config, 1, 0, Static((100.0, 0.0)), lambda: (0.0, 0.0, 5.0))
    near = SimulatedRssi.for_beacon(config, 1, 1, Static((1.0, 0.0)), lambda: (0.0, 0.0, 5.0))
    assert far.read(0.0) is None and far.dropped["below-sensitivity"] == 1
    assert near.read(0.0) is not None


def test_the_paper_preset_is_the_paper_channel_draw_for_draw() -> None:
    config = replace(RadioConfig(), shadowing_sigma_db=4.0)
    source = SimulatedRssi.for_beacon(config, 9, 3, Static((2.0, 6.0)), lambda: (1.0, 1.0, 5.0))
    model = RadioModel(shadowing_sigma_db=4.0)
    rng = np.random.default_rng([9, 3])
    distance = math.sqrt(1.0 + 25.0 + 25.0)
    assert [source.read(0.1 * k) for k in range(50)] == [
        model.rssi_dbm(distance, rng) for _ in range(50)
    ]


def test_the_field_preset_sets_every_key_and_keys_beside_it_override() -> None:
    scenario = parse_scenario(
        {"radio": {"preset": "field", "loss_rate": 0.25}, "targets": {"count": 3}}
    )
    assert scenario.radio.shadowing_decorrelation_m == 5.0
    assert scenario.radio.fading_k_db == 6.0
    assert scenario.radio.loss_rate == 0.25
    with pytest.raises(ScenarioError, match=r"\[radio\] preset = 'fast': must be one of"):
        parse_scenario({"radio": {"preset": "fast"}, "targets": {"count": 3}})
    with pytest.raises(ScenarioError, match=r"\[radio\] loss_rate = 1: must be in \[0, 1\)"):
        parse_scenario({"radio": {"loss_rate": 1}, "targets": {"count": 3}})
