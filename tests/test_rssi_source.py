"""RSSI sources: the simulated radio (the line-fed source: tests/test_line_source.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from beacon.motion import ConstantVelocity, Static
from beacon.node import DronePose
from beacon.rssi_source import SimulatedRssi
from shared.clock import NS_PER_S
from shared.messages import Truth, encode
from shared.radio import RadioModel

pytestmark = pytest.mark.pure

# --- SimulatedRssi -------------------------------------------------------------------


def test_simulated_rssi_is_eq4_at_the_3d_distance() -> None:
    model = RadioModel(tx_power_dbm=-40.0, path_loss_exponent=2.0)
    source = SimulatedRssi(
        model, Static((3.0, 4.0)), np.random.default_rng(0), lambda: (0.0, 0.0, 12.0)
    )
    rssi = source.read(0.0)
    assert rssi == pytest.approx(model.rssi_dbm(13.0))
    assert rssi is not None
    assert model.distance_3d_m(rssi) == pytest.approx(13.0)
    assert model.ground_range_m(model.distance_3d_m(rssi), 12.0) == pytest.approx(5.0)


def test_simulated_rssi_follows_the_beacon_and_the_drone() -> None:
    model = RadioModel()
    drone = [(0.0, 0.0, 0.0)]
    motion = ConstantVelocity((10.0, 0.0), (1.0, 0.0))
    source = SimulatedRssi(model, motion, np.random.default_rng(0), lambda: drone[0])
    assert source.read(0.0) == pytest.approx(model.rssi_dbm(10.0))
    assert source.read(10.0) == pytest.approx(model.rssi_dbm(20.0))
    drone[0] = (20.0, 0.0, 0.0)
    assert source.read(10.0) == pytest.approx(model.rssi_dbm(0.0))


def test_no_drone_position_no_reading() -> None:
    source = SimulatedRssi(RadioModel(), Static((0, 0)), np.random.default_rng(0), lambda: None)
    assert source.read(1.0) is None
    assert source.dropped == {}


def test_shadowing_is_seeded() -> None:
    model = RadioModel(shadowing_sigma_db=4.0)

    def run(seed: int) -> list[float | None]:
        rng = np.random.default_rng(seed)
        source = SimulatedRssi(model, Static((5.0, 5.0)), rng, lambda: (0.0, 0.0, 5.0))
        return [source.read(t * 0.1) for t in range(50)]

    assert run(1) == run(1)
    assert run(1) != run(2)
    assert len(set(run(1))) == 50


def test_too_weak_too_strong_and_bad_poses_are_dropped_and_counted() -> None:
    rng = np.random.default_rng(0)
    far = SimulatedRssi(
        RadioModel(), Static((1e4, 0.0)), rng, lambda: (0.0, 0.0, 5.0), sensitivity_dbm=-100.0
    )
    assert far.read(0.0) is None  # -40 - 80 = -120 dBm
    assert far.dropped == {"below-sensitivity": 1}
    loud = SimulatedRssi(
        RadioModel(tx_power_dbm=20.0), Static((0.0, 0.0)), rng, lambda: (0.0, 0.0, 0.0)
    )
    assert loud.read(0.0) is None  # +60 dBm at 1 cm
    assert loud.dropped == {"out-of-range": 1}
    lost = SimulatedRssi(RadioModel(), Static((0.0, 0.0)), rng, lambda: (math.nan, 0.0, 1.0))
    assert lost.read(0.0) is None
    assert lost.dropped == {"drone-position": 1}


# --- the drone's pose a simulated beacon reads at ------------------------------------


class _Samples:
    """What a subscriber's handler would hand out: Truth payloads, oldest first."""

    def __init__(self) -> None:
        self.waiting: list[SimpleNamespace] = []

    def put(self, t_s: float, x: float) -> None:
        truth = Truth(id="d1", stamp_ns=round(t_s * NS_PER_S), position=(x, 0.0, 5.0))
        data = encode(truth)
        self.waiting.append(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: data)))

    def try_recv(self) -> SimpleNamespace | None:
        return self.waiting.pop(0) if self.waiting else None


WAIT_NS = 800_000_000


def test_a_pose_is_carried_forward_half_a_second_and_older_ones_make_no_reading() -> None:
    samples = _Samples()
    pose = DronePose(cast(Any, samples), WAIT_NS)
    samples.put(0.0, 0.0)
    samples.put(0.1, 0.05)  # 0.5 m/s along x
    pose.refresh(0)
    assert pose.at(round(0.3 * NS_PER_S)) == pytest.approx((0.15, 0.0, 5.0))
    assert pose.at(round(0.6 * NS_PER_S)) == pytest.approx((0.3, 0.0, 5.0))
    # A stalled link: the pose heard is 0.6 s old; a reading of it would be of a place
    # the drone may have left, so none is made.
    assert pose.at(round(0.7 * NS_PER_S)) is None
    assert pose.withheld == 1
    samples.put(0.7, 0.35)
    pose.refresh(0)
    assert pose.at(round(0.75 * NS_PER_S)) == pytest.approx((0.375, 0.0, 5.0))
    assert pose.withheld == 1


def test_a_reading_waits_for_the_pose_of_its_time_and_is_made_where_the_drone_was() -> None:
    samples = _Samples()
    pose = DronePose(cast(Any, samples), WAIT_NS)
    ns = [round(t * NS_PER_S) for t in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 1.2)]
    # The drone stops at 0.1 s: carried forward, a reading of 0.2 s would be 0.05 m off.
    samples.put(0.0, 0.0)
    samples.put(0.1, 0.05)
    pose.refresh(0)
    assert pose.ready(ns[1], ns[1])
    assert not pose.ready(ns[2], ns[2])
    assert not pose.ready(ns[2], ns[3])
    samples.put(0.2, 0.05)
    samples.put(0.3, 0.05)
    samples.put(0.5, 0.15)  # a tick late: 0.4 s lies between two samples
    pose.refresh(0)
    assert pose.ready(ns[2], ns[3])
    assert pose.at(ns[2]) == pytest.approx((0.05, 0.0, 5.0))
    assert pose.at(ns[4]) == pytest.approx((0.1, 0.0, 5.0))
    assert pose.at(ns[0]) == pytest.approx((0.0, 0.0, 5.0))
    # No pose of its time within the wait: made from the newest pose carried forward,
    # here none (0.7 s past it).
    assert not pose.ready(ns[6], ns[6])
    assert pose.ready(ns[6], ns[6] + WAIT_NS)
    assert pose.at(ns[6]) is None
    assert pose.withheld == 1


def test_a_pose_stamped_far_ahead_is_dropped_and_the_true_ones_still_heard() -> None:
    samples = _Samples()
    pose = DronePose(cast(Any, samples), WAIT_NS)
    samples.put(0.0, 0.0)
    samples.put(60.0, 99.0)  # a stranger's sample, a minute ahead of the mission clock
    samples.put(0.1, 0.05)
    pose.refresh(round(0.1 * NS_PER_S))
    assert pose.bad == 1
    assert pose.ready(round(0.1 * NS_PER_S), round(0.1 * NS_PER_S))
    assert pose.at(round(0.05 * NS_PER_S)) == pytest.approx((0.025, 0.0, 5.0))
