"""StreamingWriter: the same file content as ``mcap.writer.Writer`` (read back by mcap's
readers, CRCs checked), and memory that does not grow with the number of chunks."""

from __future__ import annotations

import tracemalloc
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from groundstation.recording.mcap_writer import StreamingWriter

pytestmark = pytest.mark.pure


def write(writer: Any, n: int = 3000, channels: int = 7) -> None:
    writer.start(profile="", library="test")
    s1 = writer.register_schema(name="A", encoding="jsonschema", data=b'{"a": 1}')
    s2 = writer.register_schema(name="B", encoding="jsonschema", data=b"{}")
    ids = [
        writer.register_channel(
            topic=f"t/{c}",
            message_encoding="json",
            schema_id=s1 if c % 2 else s2,
            metadata={"k": str(c)},
        )
        for c in range(channels)
    ]
    writer.add_metadata(name="rangecover", data={"mission": "m"})
    writer.add_attachment(
        create_time=1, log_time=2, name="s.toml", media_type="application/toml", data=b"x = 1\n"
    )
    for i in range(n):
        # log times a little out of order, as from two recorder threads
        log_time = 1_000 + i * 10 - (5 if i % 13 == 0 else 0)
        writer.add_message(
            channel_id=ids[i % channels],
            log_time=log_time,
            data=b'{"i": %d}' % i,
            publish_time=log_time - 3,
            sequence=i // channels,
        )
        if i == n // 2:
            writer.flush()
    writer.add_metadata(name="recorder", data={"dropped": "0"})
    writer.finish()


def content(path: Path) -> dict[str, Any]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
        messages = [
            (c.topic, s.name if s else None, m.log_time, m.publish_time, m.sequence, m.data)
            for s, c, m in reader.iter_messages()
        ]
        by_topic = [(c.topic, m.log_time) for _s, c, m in reader.iter_messages(topics=["t/3"])]
        return {
            "schemas": sorted((s.id, s.name, s.encoding, s.data) for s in summary.schemas.values()),
            "channels": sorted(
                (c.id, c.topic, c.schema_id, tuple(c.metadata.items()))
                for c in summary.channels.values()
            ),
            "messages": messages,
            "by_topic": by_topic,
            "stats": (
                stats.message_count,
                stats.schema_count,
                stats.channel_count,
                stats.attachment_count,
                stats.metadata_count,
                stats.message_start_time,
                stats.message_end_time,
                dict(stats.channel_message_counts),
            ),
            "metadata": [(m.name, m.metadata) for m in reader.iter_metadata()],
            "attachments": [(a.name, a.media_type, a.data) for a in reader.iter_attachments()],
            "chunks": len(summary.chunk_indexes),
        }


@pytest.mark.parametrize(
    "compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE]
)
def test_same_content_as_the_mcap_writer(tmp_path: Path, compression: CompressionType) -> None:
    theirs, ours = tmp_path / "theirs.mcap", tmp_path / "ours.mcap"
    with open(theirs, "wb") as f:
        write(Writer(f, chunk_size=4096, compression=compression))
    with open(ours, "wb") as f:
        write(StreamingWriter(f, chunk_size=4096, compression=compression))
    mine = content(ours)
    assert mine == content(theirs)
    assert mine["chunks"] > 10
    # a plain stream read with every CRC checked sees the same messages in file order
    with open(ours, "rb") as f:
        streamed = [
            r.data for r in StreamReader(f, validate_crcs=True).records if isinstance(r, Message)
        ]
    assert len(streamed) == 3000


def test_memory_does_not_grow_with_the_number_of_chunks(tmp_path: Path) -> None:
    def traced_peak(chunks: int) -> int:
        with open(tmp_path / f"m{chunks}.mcap", "wb") as f:
            writer = StreamingWriter(f, chunk_size=2048, compression=CompressionType.NONE)
            writer.start()
            sid = writer.register_schema("A", "jsonschema", b"{}")
            ids = [writer.register_channel(f"t/{c}", "json", sid) for c in range(50)]
            tracemalloc.start()
            try:
                for i in range(chunks * 50):
                    writer.add_message(ids[i % 50], i, b"x" * 30, i, 0)
                _, peak = tracemalloc.get_traced_memory()
            finally:
                tracemalloc.stop()
            writer.finish()
        return peak

    small, large = traced_peak(20), traced_peak(400)
    # mcap's Writer keeps a 50-entry dict per chunk: ~400 × 5 kB more for the larger run
    assert large - small < 200_000
