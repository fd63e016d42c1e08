"""The MCAP side of the recorder: topics, schemas and messages into one file.

:class:`McapSink` knows nothing of Zenoh. Each topic is a channel (topic = the key
expression, message encoding ``json``); each message type is one schema (name = the
type's name, encoding ``jsonschema``, data = its JSON Schema), registered the first time
it is used. ``finish()`` writes the summary and closes the file; it is safe to call
twice and runs when the ``with`` block ends, whatever the reason.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import msgspec
from mcap.writer import CompressionType, Writer

from shared.errors import RangecoverError

PROFILE = ""
"""MCAP profile: none of the well-known ones (ros1/ros2) fits JSON messages."""
LIBRARY = "rangecover recorder"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"


class RecordingError(RangecoverError):
    """The recording file cannot be written."""

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = str(path)
        super().__init__(f"{path}: {reason}")


class McapSink:
    """Writes messages to an MCAP file; one channel per topic, one schema per type."""

    def __init__(
        self,
        path: Path,
        *,
        chunk_size: int = 1024 * 1024,
        compression: CompressionType = CompressionType.ZSTD,
    ) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
        except OSError as exc:
            raise RecordingError(path, f"cannot be opened for writing: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, int]] = {}
        """topic -> (channel id, next sequence number)"""
        self.messages = 0
        self.finished = False

    def schema_id(self, schema_type: type[msgspec.Struct]) -> int:
        name = schema_type.__name__
        sid = self._schemas.get(name)
        if sid is None:
            schema: dict[str, Any] = msgspec.json.schema(schema_type)
            data = json.dumps(schema, sort_keys=True).encode()
            sid = self._writer.register_schema(name=name, encoding=SCHEMA_ENCODING, data=data)
            self._schemas[name] = sid
        return sid

    def write(
        self,
        topic: str,
        schema_type: type[msgspec.Struct],
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None:
        """Add one message; the channel (and schema) are registered on first use."""
        if self.finished:
            raise RecordingError(self.path, f"already finished; cannot write {topic}")
        entry = self._channels.get(topic)
        if entry is None:
            cid = self._writer.register_channel(
                topic=topic,
                message_encoding=MESSAGE_ENCODING,
                schema_id=self.schema_id(schema_type),
            )
            entry = (cid, 0)
        cid, sequence = entry
        self._writer.add_message(
            channel_id=cid,
            log_time=log_time,
            data=payload,
            publish_time=publish_time,
            sequence=sequence,
        )
        self._channels[topic] = (cid, sequence + 1)
        self.messages += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name=name, data=data)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None:
        self._writer.add_attachment(
            create_time=log_time, log_time=log_time, name=name, media_type=media_type, data=data
        )

    def topics(self) -> list[str]:
        return sorted(self._channels)

    def finish(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self.finished:
            return
        self.finished = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> McapSink:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()
