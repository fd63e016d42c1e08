"""SplittingSink: parts that open alone, and no message lost or written twice at a split."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.recording.reading import open_recording
from groundstation.recording.sinks import (
    SinkOptionError,
    SinkOptions,
    add_sink_arguments,
    open_sink,
    parse_duration,
    parse_size,
    sink_options_from_args,
)
from groundstation.recording.split import SplittingSink, part_path
from shared.messages import RssiSample, decode, encode

pytestmark = pytest.mark.pure

TOPICS = [f"rangecover/m/beacon/b{i}/rssi" for i in range(3)]
NS = 1_000_000_000


def write_all(sink: SplittingSink, n: int, step_ns: int) -> list[tuple[str, int]]:
    sink.add_metadata("rangecover", {"mission": "m"})
    sink.add_attachment("s.toml", "application/toml", b"[mission]\n", 0)
    sent = []
    for k in range(n):
        topic = TOPICS[k % len(TOPICS)]
        payload = encode(
            RssiSample(beacon=f"b{k % 3}", seq=k, stamp_ns=k * step_ns, rssi_dbm=-50.0)
        )
        sink.write(topic, RssiSample, payload, k * step_ns, k * step_ns)
        sent.append((topic, k))
    sink.add_metadata("recorder", {"decode": "0"})
    sink.finish()
    return sent


def read_parts(parts: list[Path]) -> tuple[list[tuple[str, int]], dict[str, list[int]]]:
    got: list[tuple[str, int]] = []
    sequences: dict[str, list[int]] = {}
    for part in parts:
        with open(part, "rb") as f:
            for _s, channel, message in make_reader(f).iter_messages(log_time_order=False):
                got.append((channel.topic, decode(RssiSample, message.data).seq))
                sequences.setdefault(channel.topic, []).append(message.sequence)
    return got, sequences


def test_split_by_duration_neither_loses_nor_duplicates(tmp_path: Path) -> None:
    sink = SplittingSink(tmp_path / "rec.mcap", split_duration_s=2.0, flush_interval_s=None)
    sent = write_all(sink, 1000, 10_000_000)  # 10 s of log time
    assert sink.parts == [part_path(tmp_path / "rec.mcap", i) for i in range(5)]
    got, sequences = read_parts(sink.parts)
    assert got == sent
    for seqs in sequences.values():
        assert seqs == list(range(len(seqs)))  # MCAP sequence goes on across parts
    for index, part in enumerate(sink.parts):
        rec = open_recording(part)
        start, end = rec.start_end_ns()
        assert 1.99 * NS <= end - start < 2 * NS
        assert rec.metadata["rangecover"] == {"mission": "m"}  # the header in every part
        assert rec.metadata["split"]["index"] == str(index)
        assert [a.name for a in rec.attachments] == ["s.toml"]
    assert "recorder" in open_recording(sink.parts[-1]).metadata
    assert "recorder" not in open_recording(sink.parts[0]).metadata


def test_split_by_size_keeps_every_part_near_the_limit(tmp_path: Path) -> None:
    limit = 64 * 1024
    sink = SplittingSink(
        tmp_path / "big.mcap", split_size_bytes=limit, chunk_size=8 * 1024, flush_interval_s=None
    )
    sent = write_all(sink, 20_000, 1_000_000)
    assert len(sink.parts) >= 3
    got, _ = read_parts(sink.parts)
    assert got == sent
    for part in sink.parts[:-1]:
        size = part.stat().st_size
        assert limit <= size < limit + 64 * 1024  # overshoot: under a chunk plus the summary


def test_bad_limits_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SinkOptionError):
        parse_size("lots")
    with pytest.raises(SinkOptionError):
        parse_duration("-3s")
    with pytest.raises(SinkOptionError):
        parse_duration("0")
    assert parse_size("100M") == 100 * 2**20
    assert parse_size("1.5GiB") == int(1.5 * 2**30)
    assert parse_size("4096") == 4096
    assert parse_duration("90") == 90.0
    assert parse_duration("10m") == 600.0
    assert parse_duration("250ms") == 0.25
    from groundstation.recording.writer import RecordingError

    with pytest.raises(RecordingError):
        SplittingSink(tmp_path / "x.mcap", split_size_bytes=0)


def test_recorder_flags_build_the_sink(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    add_sink_arguments(parser)
    options = sink_options_from_args(
        parser.parse_args(
            ["--split-size", "1M", "--split-duration", "1h", "--flush-interval", "0.25"]
        )
    )
    assert options == SinkOptions(2**20, 3600.0, 0.25, True)
    with pytest.raises(SinkOptionError):
        sink_options_from_args(parser.parse_args(["--flush-interval", "0"]))
    sink = open_sink(tmp_path / "o.mcap", mission="m", options=options)
    sink.finish()
    assert open_recording(tmp_path / "o_000.mcap").message_count == 0
