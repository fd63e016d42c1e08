"""The MCAP side of the recorder: topics, schemas and messages into one file.

:class:`McapSink` knows nothing of Zenoh. Each topic is a channel (topic = the key
expression, message encoding ``json``); each message type is one schema (name = the
type's name, encoding ``jsonschema``, data = its JSON Schema), registered the first time
it is used. A :class:`RawSchema` (name + bytes, e.g. a Foxglove schema file) can stand
in for a message type. ``finish()`` writes the summary and closes the file; it is safe
to call twice and runs when the ``with`` block ends, whatever the reason.

Durability (the bound on a crash): messages are grouped in compressed chunks, and only
complete chunks can be read back after a crash (``python -m groundstation recover``).
The sink closes the open chunk and hands it to the operating system at least every
``flush_interval_s`` of wall time (default 0.5 s): on ``write`` when the interval has
passed, and from a small flusher thread when no message comes. So a SIGKILL of the
recording process loses at most the messages written in the last ``flush_interval_s``
(plus whatever its caller had not yet passed to ``write``). With ``fsync=True`` (the
default) the flusher thread also ``fsync``\\s the file after a flush, so a power loss
loses at most about twice the interval. A clean ``finish()`` loses nothing.

The sink is thread-safe: one lock guards the MCAP writer. The writer is
:class:`~.mcap_writer.StreamingWriter` (mcap's records, flat memory: chunk indexes are
spilled to a temporary file until the summary is written).
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Protocol

import msgspec
from mcap.writer import CompressionType

from groundstation.recording.mcap_writer import StreamingWriter
from shared.errors import RangecoverError
from shared.lifecycle import ClosedOnExit

PROFILE = ""
"""MCAP profile: none of the well-known ones (ros1/ros2) fits JSON messages."""
LIBRARY = "rangecover recorder"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_FLUSH_INTERVAL_S = 0.5
_NS = 1_000_000_000


class RecordingError(RangecoverError):
    """The recording file cannot be written."""

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = str(path)
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class RawSchema:
    """A schema given as bytes (e.g. a Foxglove JSON Schema file), not a message type."""

    name: str
    data: bytes
    encoding: str = SCHEMA_ENCODING


SchemaSource = type[msgspec.Struct] | RawSchema
"""What ``write`` accepts as a message's schema."""


class Sink(Protocol):
    """What the recorder writes to: :class:`McapSink` and the sinks that wrap it."""

    path: Path

    @property
    def messages(self) -> int: ...

    def write(
        self,
        topic: str,
        schema_type: SchemaSource,
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None: ...

    def add_metadata(self, name: str, data: dict[str, str]) -> None: ...

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None: ...

    def topics(self) -> list[str]: ...

    def finish(self) -> None: ...

    def __enter__(self) -> Sink: ...

    def __exit__(self, *exc_info: object) -> None: ...


def schema_name_and_data(schema: SchemaSource) -> tuple[str, str, bytes]:
    """(name, encoding, data) of a schema as recorded in MCAP."""
    if isinstance(schema, RawSchema):
        return schema.name, schema.encoding, schema.data
    doc: dict[str, Any] = msgspec.json.schema(schema)
    return schema.__name__, SCHEMA_ENCODING, json.dumps(doc, sort_keys=True).encode()


class FinishOnExit(ClosedOnExit):
    """``with sink:`` finishes the sink however the block ends (every sink's
    ``finish()`` is idempotent)."""

    def finish(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.finish()


class Wrapper(FinishOnExit):
    """A sink around ``inner``: all it does not override goes straight to ``inner``."""

    def __init__(self, inner: Sink) -> None:
        self.inner = inner
        self.path: Path = inner.path

    @property
    def messages(self) -> int:
        return self.inner.messages

    def write(
        self,
        topic: str,
        schema_type: SchemaSource,
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None:
        self.inner.write(topic, schema_type, payload, log_time, publish_time)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.inner.add_metadata(name, data)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None:
        self.inner.add_attachment(name, media_type, data, log_time)

    def topics(self) -> list[str]:
        return self.inner.topics()

    def finish(self) -> None:
        self.inner.finish()


class McapSink(FinishOnExit):
    """Writes messages to an MCAP file; one channel per topic, one schema per type."""

    def __init__(
        self,
        path: Path,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: CompressionType = CompressionType.ZSTD,
        flush_interval_s: float | None = DEFAULT_FLUSH_INTERVAL_S,
        fsync: bool = True,
        first_sequences: Mapping[str, int] | None = None,
    ) -> None:
        """``flush_interval_s``: close the open chunk at least this often (wall seconds);
        None or 0 turns the time-based flush off (chunks then close only by size).
        ``first_sequences``: per topic, the MCAP sequence number of its first message
        (a split recording continues its numbering across files)."""
        if flush_interval_s is not None and not flush_interval_s >= 0:
            raise RecordingError(path, f"flush interval {flush_interval_s!r} s must be >= 0")
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
        except OSError as exc:
            raise RecordingError(path, f"cannot be opened for writing: {exc.strerror}") from None
        self._writer = StreamingWriter(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._file.flush()  # the magic and header are on disk from the start
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, list[int]] = {}
        """topic -> [channel id, next sequence number]"""
        self._first_sequences = dict(first_sequences or {})
        self.messages = 0
        self.finished = False
        self.flushes = 0
        """Chunks closed by the time-based flush (not by size)."""
        self._lock = threading.Lock()
        self._flushed_at = 0
        """``messages`` at the last flush: those after it are in the open chunk."""
        self._interval_ns = round((flush_interval_s or 0.0) * _NS)
        self._due_ns = time.monotonic_ns() + self._interval_ns
        self._fsync = fsync
        self._synced = True
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if self._interval_ns > 0:
            self._flusher = threading.Thread(
                target=self._flush_loop, name=f"mcap-flush-{self.path.name}", daemon=True
            )
            self._flusher.start()

    # -- schemas and channels ------------------------------------------------------------
    def schema_id(self, schema_type: SchemaSource) -> int:
        name = schema_type.name if isinstance(schema_type, RawSchema) else schema_type.__name__
        sid = self._schemas.get(name)
        if sid is None:
            name, encoding, data = schema_name_and_data(schema_type)
            sid = self._writer.register_schema(name=name, encoding=encoding, data=data)
            self._schemas[name] = sid
        return sid

    # -- writing -------------------------------------------------------------------------
    def write(
        self,
        topic: str,
        schema_type: SchemaSource,
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None:
        """Add one message; the channel (and schema) are registered on first use."""
        with self._lock:
            if self.finished:
                raise RecordingError(self.path, f"already finished; cannot write {topic}")
            entry = self._channels.get(topic)
            if entry is None:
                cid = self._writer.register_channel(
                    topic=topic,
                    message_encoding=MESSAGE_ENCODING,
                    schema_id=self.schema_id(schema_type),
                )
                entry = self._channels[topic] = [cid, self._first_sequences.get(topic, 0)]
            self._writer.add_message(
                channel_id=entry[0],
                log_time=log_time,
                data=payload,
                publish_time=publish_time,
                sequence=entry[1],
            )
            entry[1] += 1
            self.messages += 1
            if self._interval_ns > 0 and time.monotonic_ns() >= self._due_ns:
                self._flush_locked()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        with self._lock:
            self._check_open(f"metadata {name!r}")
            self._writer.add_metadata(name=name, data=data)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None:
        with self._lock:
            self._check_open(f"attachment {name!r}")
            self._writer.add_attachment(
                create_time=log_time,
                log_time=log_time,
                name=name,
                media_type=media_type,
                data=data,
            )

    def _check_open(self, what: str) -> None:
        if self.finished:
            raise RecordingError(self.path, f"already finished; cannot add {what}")

    def topics(self) -> list[str]:
        with self._lock:
            return sorted(self._channels)

    def next_sequences(self) -> dict[str, int]:
        """Per topic, the sequence number its next message would get."""
        with self._lock:
            return {topic: seq for topic, (_cid, seq) in self._channels.items()}

    @property
    def size_bytes(self) -> int:
        """Bytes written to the file so far (closed chunks and records; not the open chunk)."""
        with self._lock:
            return self._file.tell() if not self.finished else self.path.stat().st_size

    # -- durability ----------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open chunk now and hand everything to the operating system."""
        with self._lock:
            if not self.finished:
                self._flush_locked()

    def _flush_locked(self) -> None:
        if self.messages != self._flushed_at:
            self._writer.flush()
            self.flushes += 1
            self._synced = False
        self._flushed_at = self.messages
        self._due_ns = time.monotonic_ns() + self._interval_ns

    def _flush_loop(self) -> None:
        while True:
            wait_ns = self._due_ns - time.monotonic_ns()
            if self._stop.wait(max(wait_ns, 0) / _NS):
                return
            sync_fd: int | None = None
            with self._lock:
                if self.finished:
                    return
                if time.monotonic_ns() >= self._due_ns:
                    self._flush_locked()
                if self._fsync and not self._synced:
                    self._synced = True
                    sync_fd = self._file.fileno()
            if sync_fd is not None:
                # Outside the lock: writers go on while the disk catches up.
                with contextlib.suppress(OSError):  # closed meanwhile by finish(), which syncs
                    os.fsync(sync_fd)

    # -- end -----------------------------------------------------------------------------
    def finish(self) -> None:
        """Write the summary and close the file (idempotent)."""
        with self._lock:
            if self.finished:
                return
            self.finished = True
            self._stop.set()
            try:
                self._writer.finish()
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
            finally:
                self._file.close()
        if self._flusher is not None and self._flusher is not threading.current_thread():
            self._flusher.join()
