"""The line-fed RSSI source: every line one reading, queued in order, handed out at its
stamp (or at once), bad lines dropped and counted by reason."""

from __future__ import annotations

import io
import os
import time
from pathlib import Path

import pytest

from beacon.line_source import LINE_REASONS, LineRssiFeed, LineRssiSource, Reading
from beacon.rssi_source import RssiSource, RssiSourceError
from shared.errors import RangecoverError

pytestmark = pytest.mark.pure


def test_every_line_is_one_reading_in_order() -> None:
    feed = LineRssiFeed(["b01", "b02"])
    assert feed.feed(["b01 -50.5\n", "b02 -61\n", "b01 -52.25\r\n", "\n", "   \n"]) == 3
    b1, b2 = feed.source("b01"), feed.source("b02")
    assert b1.read(0.0) == -50.5
    assert b1.read(0.0) == -52.25
    assert b1.read(0.1) is None  # taken: nothing new
    assert b2.read(0.1) == -61.0
    assert feed.accepted == 3 and feed.pending == 0
    assert feed.dropped == {}  # blank lines are not bad lines
    feed.feed_line("b01\t-70")
    assert b1.due(0.2) == [Reading(-70.0)]


def test_stamped_readings_are_handed_out_when_their_time_comes() -> None:
    feed = LineRssiFeed(["b01"])
    lines = ["b01 -50 1.0", "b01 -51 1.05", "b01 -52", "b01 -53 2.5", "b01 -54 2.0", "b01 -9 -1"]
    assert feed.feed(lines) == 4
    assert feed.dropped == {"stamp-order": 1, "bad-stamp": 1}
    source = feed.source("b01")
    assert source.due(0.99) == []
    # -52 has no stamp: due at once, but behind the stamped readings before it (in order)
    assert source.due(1.01) == [Reading(-50.0, 1_000_000_000)]
    assert source.due(1.1) == [Reading(-51.0, 1_050_000_000), Reading(-52.0)]
    assert source.due(2.49) == []
    assert source.due(2.5) == [Reading(-53.0, 2_500_000_000)]
    assert feed.pending == 0


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"b01 -5\xff\n", "decode"),
        ("b01 " + "1" * 300, "too-long"),
        ("b01", "fields"),
        ("b01 -50 1.0 extra", "fields"),
        ("b0/1 -50", "bad-id"),
        ("b01 loud", "not-a-number"),
        ("b01 -50dBm", "not-a-number"),
        ("b01 -5_0", "not-a-number"),
        ("b01 nan", "non-finite"),
        ("b01 -inf", "non-finite"),
        ("b01 -250", "out-of-range"),
        ("b01 51", "out-of-range"),
        ("b99 -50", "unknown-id"),
        ("b01 -50 soon", "bad-stamp"),
        ("b01 -50 -0.5", "bad-stamp"),
        ("b01 -50 nan", "bad-stamp"),
        ("b01 -50 1e300", "bad-stamp"),
    ],
)
def test_bad_lines_are_dropped_and_counted_by_reason(line: str | bytes, reason: str) -> None:
    assert reason in LINE_REASONS
    feed = LineRssiFeed(["b01"])
    assert feed.feed_line(line) is None
    assert feed.dropped == {reason: 1}
    assert feed.take("b01") is None


def test_sources_register_their_ids_unknown_ids_are_counted() -> None:
    feed = LineRssiFeed()
    source = feed.source("hiker-7")
    lines = ["hiker-7 -60", "hiker-8 -61", "hiker-8 -62", "zz -1"]
    assert feed.feed(lines) == 1
    assert source.read(0.0) == -60.0
    assert feed.dropped == {"unknown-id": 3}
    assert feed.unknown_ids == {"hiker-8": 2, "zz": 1}
    assert feed.beacon_ids == ("hiker-7",)


def test_bytes_lines_are_decoded() -> None:
    feed = LineRssiFeed(["b01"])
    assert feed.feed([b"b01 -48\n", bytearray(b"b01 -47\n")]) == 2
    assert (feed.take("b01"), feed.take("b01")) == (-48.0, -47.0)


def test_source_over_its_own_stream_is_drained_at_its_end() -> None:
    stream = io.StringIO("b01 -50\nb02 -60\ngarbage\nb01 -55\n")
    with LineRssiSource("b01", stream) as source:
        assert source.feed.wait_finished(5.0)
        assert not source.feed.drained  # two readings wait
        assert [r.rssi_dbm for r in source.due(0.0)] == [-50.0, -55.0]
        assert source.feed.drained
        assert source.dropped == {"unknown-id": 1, "fields": 1}
        assert source.feed.unknown_ids == {"b02": 1}
        assert source.feed.error is None


def test_a_long_file_is_read_no_faster_than_it_is_handed_out() -> None:
    feed = LineRssiFeed(["b1"], max_pending=10)
    feed.start(io.StringIO("".join(f"b1 -{40 + k % 50}\n" for k in range(100))))
    time.sleep(0.2)
    assert feed.pending == 10 and not feed.finished  # the reader waits for room
    taken = []
    while len(taken) < 100:
        taken += feed.due("b1", 0.0)
        time.sleep(0.001)
    assert [r.rssi_dbm for r in taken] == [-(40.0 + k % 50) for k in range(100)]
    assert feed.wait_finished(5.0) and feed.drained and feed.dropped == {}
    feed.close()


def test_follow_reads_lines_appended_to_a_file(tmp_path: Path) -> None:
    path = tmp_path / "scan.txt"
    path.write_text("b1 -41\n")
    with open(path, "rb") as stream, LineRssiFeed(["b1"]) as feed:
        feed.start(stream, follow=True)
        deadline = time.monotonic() + 5
        while feed.accepted < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        with open(path, "a") as more:
            more.write("b1 -42\n")
        while feed.accepted < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not feed.finished
        assert [r.rssi_dbm for r in feed.due("b1", 0.0)] == [-41.0, -42.0]
        feed.close()
        assert feed.wait_finished(2.0)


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
