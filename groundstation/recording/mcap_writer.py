"""An MCAP writer whose memory stays flat however long and wide the recording.

Why not ``mcap.writer.Writer`` alone: it keeps every chunk's index (a dict from channel
to message-index offset) as Python objects until ``finish()``, then builds the whole
summary in memory. With 1000 beacons a chunk indexes ~1250 channels; an hour at
10 Hz is ~14 000 chunks, and memory grew by 42 MB per million samples
(``python -m bench mcap``). Here each chunk index is serialized the moment its chunk
closes and spilled to an anonymous temporary file; ``finish()`` streams the summary to
the output with its CRC computed on the way. Memory is then O(open chunk + channels).

The records themselves are those of the ``mcap`` package (``mcap.records``: Header,
Schema, Channel, Chunk, ChunkIndex, Statistics, …), so the bytes follow its spec; only
Message and MessageIndex records are packed here directly (they are the hot path and
their layout is fixed by the spec: opcode, u64 length, then the fields). The API is the
part of ``mcap.writer.Writer`` the recorder uses; files read back with mcap's own
readers and with Foxglove's ``@mcap/core`` (tests/test_mcap_js.py).
"""

from __future__ import annotations

import struct
import tempfile
import zlib
from array import array
from typing import IO, Any

import lz4.frame  # type: ignore[import-untyped]
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import CompressionType

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE = struct.Struct("<BQHIQQ")
"""opcode, record length, channel id, sequence, log time, publish time (then data)."""
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct("<BQHI")
_COPY_BLOCK = 1 << 20


class _OpenChunk:
    """The chunk being filled: its bytes, and per channel (log time, offset) pairs."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.messages = 0
        self.start = 0
        self.end = 0
        self.index: dict[int, array[int]] = {}

    def add(self, data: bytes) -> None:
        self.parts.append(data)
        self.size += len(data)


class StreamingWriter:
    """Writes an MCAP file (chunked, indexed, with statistics) in flat memory."""

    def __init__(
        self,
        output: IO[bytes],
        chunk_size: int = 1024 * 1024,
        compression: CompressionType = CompressionType.ZSTD,
    ) -> None:
        self._out = output
        self._chunk_size = chunk_size
        self._compression = compression
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk = _OpenChunk()
        self._spill: IO[bytes] = tempfile.TemporaryFile(prefix="mcap-chunk-index-")  # noqa: SIM115
        self._spilled = 0
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._chunk_count = 0
        self._start_time = 0
        self._end_time = 0
        self._builder = RecordBuilder()
        self._finished = False

    # -- the mcap.writer.Writer API used by the recorder ------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._out.write(MAGIC)
        Header(profile=profile, library=library).write(self._builder)
        self._out.write(self._builder.end())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._schemas[sid] = schema
        self._in_chunk(schema)
        return sid

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        cid = len(self._channels) + 1
        channel = Channel(
            id=cid,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._channels[cid] = channel
        self._counts[cid] = 0
        self._in_chunk(channel)
        return cid

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        chunk = self._chunk
        if chunk.messages == 0:
            chunk.start = chunk.end = log_time
        elif log_time < chunk.start:
            chunk.start = log_time
        elif log_time > chunk.end:
            chunk.end = log_time
        index = chunk.index.get(channel_id)
        if index is None:  # a channel's first message in this chunk: check it once here
            if channel_id not in self._counts:
                raise ValueError(f"channel {channel_id} was never registered")
            index = chunk.index[channel_id] = array("Q")
        index.append(log_time)
        index.append(chunk.size)
        chunk.add(
            _MESSAGE.pack(
                Opcode.MESSAGE,
                _MESSAGE_FIELDS + len(data),
                channel_id,
                sequence & 0xFFFFFFFF,
                log_time,
                publish_time,
            )
        )
        chunk.add(data)
        chunk.messages += 1
        if chunk.size > self._chunk_size:
            self._finalize_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._out.tell()
        Metadata(name=name, metadata=data).write(self._builder)
        record = self._builder.end()
        self._out.write(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    def add_attachment(
        self, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        offset = self._out.tell()
        Attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
        ).write(self._builder)
        record = self._builder.end()
        self._out.write(record)
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=len(record),
                create_time=create_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the output."""
        self._finalize_chunk()
        self._out.flush()

    def finish(self) -> None:
        """Close the last chunk and write the summary, footer and magic."""
        if self._finished:
            return
        self._finished = True
        self._finalize_chunk()
        DataEnd(data_section_crc=0).write(self._builder)
        self._out.write(self._builder.end())
        summary = _Summary(self._out)
        summary.group(Opcode.SCHEMA, list(self._schemas.values()))
        summary.group(Opcode.CHANNEL, list(self._channels.values()))
        summary.group(
            Opcode.STATISTICS,
            [
                Statistics(
                    attachment_count=len(self._attachment_indexes),
                    channel_count=len(self._channels),
                    channel_message_counts=dict(self._counts),
                    chunk_count=self._chunk_count,
                    message_count=self._message_count,
                    message_end_time=self._end_time,
                    message_start_time=self._start_time,
                    metadata_count=len(self._metadata_indexes),
                    schema_count=len(self._schemas),
                )
            ],
        )
        self._spill.seek(0)
        summary.copy_group(Opcode.CHUNK_INDEX, self._spill, self._spilled)
        self._spill.close()
        summary.group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        summary.group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary.end()

    # -- chunks ---------------------------------------------------------------------------
    def _in_chunk(self, record: Any) -> None:
        record.write(self._builder)
        self._chunk.add(self._builder.end())

    def _finalize_chunk(self) -> None:
        chunk = self._chunk
        if chunk.messages == 0:
            return
        self._chunk = _OpenChunk()
        # The file's statistics, a chunk at a time (every message is in one chunk).
        if self._message_count == 0:
            self._start_time, self._end_time = chunk.start, chunk.end
        else:
            self._start_time = min(self._start_time, chunk.start)
            self._end_time = max(self._end_time, chunk.end)
        self._message_count += chunk.messages
        data = b"".join(chunk.parts)
        if self._compression == CompressionType.ZSTD:
            name, packed = "zstd", zstandard.compress(data)
        elif self._compression == CompressionType.LZ4:
            name, packed = "lz4", lz4.frame.compress(data)
        else:
            name, packed = "", data
        start_offset = self._out.tell()
        Chunk(
            compression=name,
            data=packed,
            message_end_time=chunk.end,
            message_start_time=chunk.start,
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        ).write(self._builder)
        record = self._builder.end()
        self._out.write(record)
        index_start = start_offset + len(record)
        offsets: dict[int, int] = {}
        position = index_start
        for channel_id, pairs in chunk.index.items():
            self._counts[channel_id] += len(pairs) // 2  # (log time, offset) per message
            offsets[channel_id] = position
            body = pairs.tobytes() if _LITTLE_ENDIAN else _swapped(pairs)
            self._out.write(
                _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(body), channel_id, len(body))
            )
            self._out.write(body)
            position += _INDEX_HEAD.size + len(body)
        ChunkIndex(
            chunk_length=len(record),
            chunk_start_offset=start_offset,
            compression=name,
            compressed_size=len(packed),
            message_end_time=chunk.end,
            message_index_length=position - index_start,
            message_index_offsets=offsets,
            message_start_time=chunk.start,
            uncompressed_size=len(data),
        ).write(self._builder)
        spilled = self._builder.end()
        self._spill.write(spilled)
        self._spilled += len(spilled)
        self._chunk_count += 1


_LITTLE_ENDIAN = array("H", [1]).tobytes() == b"\x01\x00"


def _swapped(values: array[int]) -> bytes:
    copy = array(values.typecode, values)
    copy.byteswap()
    return copy.tobytes()


class _Summary:
    """Writes the summary section group by group, with its CRC and offsets."""

    def __init__(self, out: IO[bytes]) -> None:
        self.out = out
        self.start = out.tell()
        self.position = self.start
        self.crc = 0
        self.offsets: list[SummaryOffset] = []
        self.builder = RecordBuilder()

    def _write(self, data: bytes) -> None:
        self.out.write(data)
        self.crc = zlib.crc32(data, self.crc)
        self.position += len(data)

    def group(self, opcode: int, records: list[Any]) -> None:
        start = self.position
        for record in records:
            record.write(self.builder)
            self._write(self.builder.end())
        self.offsets.append(SummaryOffset(opcode, start, self.position - start))

    def copy_group(self, opcode: int, source: IO[bytes], length: int) -> None:
        start = self.position
        left = length
        while left > 0:
            block = source.read(min(left, _COPY_BLOCK))
            if not block:
                break
            self._write(block)
            left -= len(block)
        self.offsets.append(SummaryOffset(opcode, start, self.position - start))

    def end(self) -> None:
        offsets_start = self.position
        for offset in self.offsets:
            offset.write(self.builder)
            self._write(self.builder.end())
        length = self.position - self.start
        summary_start = 0 if length == 0 else self.start
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offsets_start), self.crc
        )
        Footer(
            summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc
        ).write(self.builder)
        self.out.write(self.builder.end())
        self.out.write(MAGIC)
