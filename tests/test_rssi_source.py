"""RSSI sources: the simulated radio and the line-stream reader of a real one."""

from __future__ import annotations

import io
import math
import os

import numpy as np
import pytest

from beacon.motion import ConstantVelocity, Static
from beacon.rssi_source import (
    LINE_REASONS,
    LineRssiFeed,
    LineRssiSource,
    RssiSource,
    RssiSourceError,
    SimulatedRssi,
)
from shared.errors import RangecoverError
from shared.radio import RadioModel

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


# --- LineRssiFeed / LineRssiSource ---------------------------------------------------


def test_newest_reading_per_beacon_from_one_stream() -> None:
    feed = LineRssiFeed(["b01", "b02"])
    assert feed.feed(["b01 -50.5\n", "b02 -61\n", "b01 -52.25\r\n", "\n", "   \n"]) == 3
    b1, b2 = feed.source("b01"), feed.source("b02")
    assert b1.read(0.0) == -52.25  # the newest
    assert b1.read(0.1) is None  # taken: nothing new
    assert b2.read(0.1) == -61.0
    assert feed.superseded == 1
    assert feed.accepted == 3
    assert feed.dropped == {}  # blank lines are not bad lines
    feed.feed_line("b01\t-70")
    assert b1.read(0.2) == -70.0


def test_sources_register_their_ids_unknown_ids_are_counted() -> None:
    feed = LineRssiFeed()
    source = feed.source("hiker-7")
    lines = ["hiker-7 -60", "hiker-8 -61", "hiker-8 -62", "zz -1"]
    assert feed.feed(lines) == 1
    assert source.read(0.0) == -60.0
    assert feed.dropped == {"unknown-id": 3}
    assert feed.unknown_ids == {"hiker-8": 2, "zz": 1}
    assert feed.beacon_ids == ("hiker-7",)


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"b01 -5\xff\n", "decode"),
        ("b01 " + "1" * 300, "too-long"),
        ("b01", "fields"),
        ("b01 -50 extra", "fields"),
        ("b0/1 -50", "bad-id"),
        ("b01 loud", "not-a-number"),
        ("b01 -50dBm", "not-a-number"),
        ("b01 -5_0", "not-a-number"),
        ("b01 nan", "non-finite"),
        ("b01 -inf", "non-finite"),
        ("b01 -250", "out-of-range"),
        ("b01 51", "out-of-range"),
        ("b99 -50", "unknown-id"),
    ],
)
def test_bad_lines_are_dropped_and_counted_by_reason(line: str | bytes, reason: str) -> None:
    assert reason in LINE_REASONS
    feed = LineRssiFeed(["b01"])
    assert feed.feed_line(line) is None
    assert feed.dropped == {reason: 1}
    assert feed.take("b01") is None


def test_bytes_lines_are_decoded() -> None:
    feed = LineRssiFeed(["b01"])
    assert feed.feed([b"b01 -48\n", bytearray(b"b01 -47\n")]) == 2
    assert feed.take("b01") == -47.0


def test_source_over_its_own_stream() -> None:
    stream = io.StringIO("b01 -50\nb02 -60\ngarbage\nb01 -55\n")
    with LineRssiSource("b01", stream) as source:
        assert source.feed.wait_finished(5.0)
        assert source.read(0.0) == -55.0
        assert source.read(0.1) is None
        assert source.dropped == {"unknown-id": 1, "fields": 1}
        assert source.feed.unknown_ids == {"b02": 1}
        assert source.feed.error is None


def test_feed_over_a_real_pipe_serves_many_beacons() -> None:
    read_fd, write_fd = os.pipe()
    with (
        os.fdopen(read_fd, "rb") as reader,
        os.fdopen(write_fd, "wb", buffering=0) as writer,
        LineRssiFeed(["b1", "b2", "b3"]) as feed,
    ):
        sources: list[RssiSource] = [feed.source(f"b{i}") for i in (1, 2, 3)]
        feed.start(reader)
        writer.write(b"b1 -41\nb2 -42\nb3 -43\nb4 -44\n\xfe\xfe\n")
        writer.close()
        assert feed.wait_finished(5.0)
        assert [s.read(0.0) for s in sources] == [-41.0, -42.0, -43.0]
        assert feed.dropped == {"unknown-id": 1, "decode": 1}
        assert feed.error is None
        feed.close()  # twice is fine


def test_a_text_stream_that_is_not_utf8_ends_the_pump_with_the_error_kept() -> None:
    stream = io.TextIOWrapper(io.BytesIO(b"b1 -41\n" + b"b1 -42\n" * 5000 + b"\xff\n"), "utf-8")
    feed = LineRssiFeed(["b1"])
    accepted = feed.pump(stream)
    assert feed.finished
    assert isinstance(feed.error, UnicodeDecodeError)
    assert accepted == feed.accepted >= 1


def test_wrong_use_raises_a_clear_error() -> None:
    with pytest.raises(RssiSourceError, match="exactly one") as info:
        LineRssiSource("b1")
    assert isinstance(info.value, RangecoverError)
    with pytest.raises(RssiSourceError, match="exactly one"):
        LineRssiSource("b1", io.StringIO(""), feed=LineRssiFeed())
    with pytest.raises(RssiSourceError, match="beacon id"):
        LineRssiFeed(["bad id"])
    feed = LineRssiFeed()
    feed.start(io.StringIO(""))
    with pytest.raises(RssiSourceError, match="already"):
        feed.start(io.StringIO(""))
    feed.close()
