"""Range filtering: RSSI → 3D → 2D (eq. 5) → constant-velocity Kalman filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.ranging import RangeBank, RangeFilterConfig
from shared.radio import RadioModel

pytestmark = pytest.mark.pure

MODEL = RadioModel(tx_power_dbm=-40.0, path_loss_exponent=2.0)


def bank(sigma_db: float = 0.0, max_beacons: int = 10) -> RangeBank:
    model = RadioModel(-40.0, 2.0, sigma_db)
    return RangeBank(model, RangeFilterConfig(), max_beacons)


def rssi_at(ground: float, z: float) -> float:
    return MODEL.rssi_dbm(math.hypot(ground, z))


def test_first_sample_is_the_2d_range_at_the_drone_altitude() -> None:
    b = bank()
    assert b.observe("a", rssi_at(4.0, 3.0), 0.0, 3.0) is None
    r = b.ranges(0.0)["a"]
    assert r.d == pytest.approx(4.0, rel=1e-9)
    assert r.rate == 0.0


def test_noise_free_tracking_of_a_receding_target_lags_little() -> None:
    # the range grows at 0.5 m/s from 2 m; sampled at 10 Hz with slightly irregular times
    b = bank()
    jitter = np.random.default_rng(3).uniform(-0.02, 0.02, 200)
    for i in range(200):
        t = 0.1 * i + jitter[i]
        assert b.observe("a", rssi_at(2.0 + 0.5 * t, 5.0), t, 5.0) is None
    r = b.ranges(20.0)["a"]
    assert r.rate == pytest.approx(0.5, abs=0.01)
    assert r.d == pytest.approx(12.0, abs=0.02)


def test_noise_free_turning_range_rate_follows() -> None:
    # drone on a circle of radius 1 m round (0, 0), target at (5, 0): ḋ varies smoothly
    b = bank()
    errors = []
    for i in range(400):
        t = 0.1 * i
        p = (math.cos(0.5 * t), math.sin(0.5 * t))
        d = math.dist(p, (5.0, 0.0))
        b.observe("a", rssi_at(d, 5.0), t, 5.0)
        rate = (p[0] - 5.0) * -0.5 * math.sin(0.5 * t) / d + p[1] * 0.5 * math.cos(0.5 * t) / d
        if i > 50:
            errors.append(abs(b.ranges(t)["a"].rate - rate))
    assert max(errors) < 0.02  # the true |ḋ| reaches 0.5 m/s


def test_prediction_extrapolates_to_the_step_time() -> None:
    b = bank()
    for i in range(50):
        b.observe("a", rssi_at(10.0 - 0.2 * i * 0.1, 5.0), 0.1 * i, 5.0)
    later = b.ranges(4.9 + 0.05)["a"]
    assert later.d == pytest.approx(10.0 - 0.2 * 4.95, abs=0.01)


def test_stale_samples_are_dropped() -> None:
    b = bank()
    assert b.observe("a", -50.0, 1.0, 5.0) is None
    assert b.observe("a", -50.0, 0.5, 5.0) == "rssi/stale"
    assert b.observe("a", -50.0, 1.0, 5.0) is None  # same time: kept


def test_beacons_past_the_limit_are_dropped_until_one_is_forgotten() -> None:
    b = bank(max_beacons=2)
    assert b.observe("a", -50.0, 0.0, 5.0) is None
    assert b.observe("b", -50.0, 0.0, 5.0) is None
    assert b.observe("c", -50.0, 0.0, 5.0) == "beacon/overflow"
    assert b.observe("a", -50.0, 0.1, 5.0) is None  # known ones still update
    b.forget("a")
    assert "a" not in b and len(b) == 1
    assert b.observe("c", -50.0, 0.2, 5.0) is None
    assert set(b.beacons()) == {"b", "c"}


def test_out_of_range_rssi_is_dropped_not_raised() -> None:
    b = bank()
    assert b.observe("a", 999.0, 0.0, 5.0) == "rssi/range"
    assert b.observe("a", -50.0, 0.0, -1.0) == "rssi/range"  # impossible altitude
    assert len(b) == 0


def test_closer_than_the_altitude_gives_zero_range() -> None:
    b = bank()
    b.observe("a", MODEL.rssi_dbm(4.0), 0.0, 5.0)
    assert b.ranges(0.0)["a"].d == 0.0


def test_measurement_noise_follows_shadowing_with_a_floor() -> None:
    config = RangeFilterConfig()
    quiet, noisy = RadioModel(shadowing_sigma_db=0.0), RadioModel(shadowing_sigma_db=2.0)
    assert config.variance(quiet, 5.0, 4.0) == pytest.approx(config.floor_m**2)
    s = 2.0 * math.log(10) / 20.0
    assert config.variance(noisy, 5.0, 4.0) == pytest.approx((s * 5.0 * 5.0 / 4.0) ** 2 + 1e-6)


def test_filter_reduces_shadowing_noise_on_a_static_range() -> None:
    rng = np.random.default_rng(7)
    model = RadioModel(-40.0, 2.0, 2.0)
    b = bank(sigma_db=2.0)
    raw, filtered = [], []
    for i in range(300):
        p = model.rssi_dbm(math.hypot(6.0, 5.0), rng)
        b.observe("a", p, 0.1 * i, 5.0)
        if i >= 100:
            raw.append(model.ground_range_m(model.distance_3d_m(p), 5.0) - 6.0)
            filtered.append(b.ranges(0.1 * i)["a"].d - 6.0)
    assert np.std(filtered) < 0.5 * np.std(raw)
    assert abs(float(np.mean(filtered))) < 0.5


def test_the_batch_is_filterpys_kalman_filter_sample_for_sample() -> None:
    # Reference: one filterpy KalmanFilter per beacon, fed the same samples, with the
    # same F, Q, H, R and first state; the bank folds them in batches (a step at a time,
    # a beacon sometimes twice in one step).
    from filterpy.kalman import KalmanFilter

    sigma_db = 2.0
    model = RadioModel(-40.0, 2.0, sigma_db)
    config = RangeFilterConfig(accel_sigma=0.5)
    b = RangeBank(model, config, 10)
    rng = np.random.default_rng(11)
    ref: dict[str, KalmanFilter] = {}
    last_t: dict[str, float] = {}
    for step in range(120):
        t_step = 0.1 * step
        for beacon in ("a", "b", "c") + (("a",) if step % 7 == 3 else ()):
            t = t_step + float(rng.uniform(0.0, 0.05))
            if beacon in last_t and t < last_t[beacon]:
                t = last_t[beacon]
            z = 5.0 + 0.5 * math.sin(step)
            truth = 4.0 + 3.0 * math.sin(0.05 * step + ord(beacon))
            rssi = model.rssi_dbm(math.hypot(truth, z), rng)
            assert b.observe(beacon, rssi, t, z) is None
            d3 = model.distance_3d_m(rssi)
            ground = model.ground_range_m(d3, z)
            var = config.variance(model, d3, ground)
            kf = ref.get(beacon)
            if kf is None:
                kf = ref[beacon] = KalmanFilter(dim_x=2, dim_z=1)
                kf.x = np.array([ground, 0.0])
                kf.P = np.diag([var, config.rate_sigma0**2])
                kf.H = np.array([[1.0, 0.0]])
            else:
                dt = t - last_t[beacon]
                if dt > 0:
                    q = config.accel_sigma**2
                    f = np.array([[1.0, dt], [0.0, 1.0]])
                    kf.predict(F=f, Q=q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]]))
                kf.update(ground, R=var)
            last_t[beacon] = t
        at = t_step + 0.06
        table = b.ranges(at)
        for beacon, kf in ref.items():
            ahead = max(at - last_t[beacon], 0.0)
            d = max(float(kf.x[0]) + float(kf.x[1]) * ahead, 0.0)
            p = kf.P
            var = float(p[0, 0]) + ahead * (2 * float(p[0, 1]) + ahead * float(p[1, 1]))
            got = table[beacon]
            assert got.d == pytest.approx(d, rel=1e-9, abs=1e-9)
            assert got.rate == pytest.approx(float(kf.x[1]), rel=1e-9, abs=1e-9)
            assert got.var == pytest.approx(var, rel=1e-9, abs=1e-12)


def test_a_reading_beyond_the_model_range_is_dropped_as_the_model_says() -> None:
    # -200 dBm at p_t = -40 dBm, ε = 2 is 10⁸ m: beyond shared.radio's 10⁷ m.
    b = bank()
    assert b.observe("a", -200.0, 0.0, 5.0) == "rssi/range"
    far = MODEL.rssi_dbm(0.999e7)
    assert b.observe("a", far, 0.0, 5.0) is None
    assert b.observe("a", MODEL.rssi_dbm(1e7) - 0.01, 0.1, 5.0) == "rssi/range"
    assert b.observe("a", math.nan, 0.2, 5.0) == "rssi/range"
