"""Reading a recording back: checks first, then messages, for replay, analysis, recover.

:func:`open_recording` checks that a file is a complete MCAP file and reads its
summary, metadata and attachments into a :class:`IndexedRecording`; an empty file, a file that
is not MCAP, or a truncated one (writer killed: no footer or summary) raises
:class:`RecordingReadError` with one line that says which and what to do.

Channels fall in three kinds (:func:`classify`): *mission* channels (a key of the
mission's key space, JSON, with the schema of the message type that key carries),
*view* channels (Foxglove views, ``/viz/…``), and *foreign* ones (anything else: another
program's topics, another schema). Replay and analysis use the mission channels, skip
the others and name the foreign ones.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import msgspec
import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from groundstation.recording.foxglove import is_view_topic
from groundstation.recording.mcap_writer import MAGIC
from groundstation.recording.topics import LivelinessChange, message_type_of_key
from shared.errors import RangecoverError
from shared.keys import ROOT, alive_of_key, log_of_key
from shared.messages import LogRecord

MISSION_METADATA = "rangecover"
RECORDER_METADATA = "recorder"
RECOVER_HINT = "recover it first: python -m groundstation recover IN OUT"


class RecordingReadError(RangecoverError):
    """A recording cannot be read (empty, not MCAP, truncated, unreadable)."""

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def check_magic(path: Path) -> int:
    """The file's size, after checking that it exists, is not empty and starts as MCAP."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except FileNotFoundError:
        raise RecordingReadError(path, "no such file") from None
    except IsADirectoryError:
        raise RecordingReadError(path, "is a directory, not an MCAP file") from None
    except OSError as exc:
        raise RecordingReadError(path, f"cannot be read: {exc.strerror}") from None
    if size == 0:
        raise RecordingReadError(path, "is empty (0 bytes): not an MCAP recording")
    if head != MAGIC[: len(head)] or len(head) < len(MAGIC):
        raise RecordingReadError(path, "is not an MCAP file (no MCAP magic at its start)")
    return size


@dataclass(frozen=True)
class Attached:
    name: str
    media_type: str
    data: bytes


@dataclass
class IndexedRecording:
    """A complete MCAP file's summary, metadata and attachments."""

    path: Path
    size: int
    summary: Summary
    metadata: dict[str, dict[str, str]]
    attachments: list[Attached]
    mission: str | None
    message_count: int
    channel_counts: dict[int, int] = field(default_factory=dict)

    @property
    def channels(self) -> dict[int, Channel]:
        return self.summary.channels

    @property
    def schemas(self) -> dict[int, Schema]:
        return self.summary.schemas

    def schema_of(self, channel: Channel) -> Schema | None:
        return self.summary.schemas.get(channel.schema_id)

    def start_end_ns(self) -> tuple[int, int]:
        stats = self.summary.statistics
        if stats is None or stats.message_count == 0:
            return (0, 0)
        return (stats.message_start_time, stats.message_end_time)


READ_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    ValueError,  # includes mcap's CRCValidationError
    EOFError,
    OSError,
    KeyError,
    RuntimeError,  # lz4
    zstandard.ZstdError,
)
"""What a damaged file can make the mcap reader raise."""


def open_recording(path: Path | str) -> IndexedRecording:
    """Check ``path`` and read its summary (see the module doc)."""
    path = Path(path)
    size = check_magic(path)
    try:
        with open(path, "rb") as f:
            reader = SeekingReader(f, record_size_limit=max(size, 1 << 20))
            tail = _tail_ok(f, size)
            if not tail:
                raise RecordingReadError(
                    path, f"is truncated or was not finished (no MCAP footer); {RECOVER_HINT}"
                )
            summary = reader.get_summary()
            if summary is None:
                raise RecordingReadError(path, f"has no summary section (no index); {RECOVER_HINT}")
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments = [
                Attached(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()
            ]
    except RecordingReadError:
        raise
    except READ_ERRORS as exc:
        raise RecordingReadError(
            path, f"is not a readable MCAP file ({exc}); {RECOVER_HINT}"
        ) from None
    stats = summary.statistics
    counts = dict(stats.channel_message_counts) if stats is not None else {}
    total = stats.message_count if stats is not None else 0
    return IndexedRecording(
        path=path,
        size=size,
        summary=summary,
        metadata=metadata,
        attachments=attachments,
        mission=mission_of(metadata, summary.channels.values()),
        message_count=total,
        channel_counts=counts,
    )


def _tail_ok(f: IO[bytes], size: int) -> bool:
    if size < 2 * len(MAGIC) + 1 + 8 + 20:
        return False
    f.seek(size - len(MAGIC))
    return f.read(len(MAGIC)) == MAGIC


def mission_of(metadata: dict[str, dict[str, str]], channels: Iterable[Channel]) -> str | None:
    """The mission: from the ``rangecover`` metadata, else the prefix of the topics."""
    name = metadata.get(MISSION_METADATA, {}).get("mission")
    if name:
        return name
    for channel in channels:
        parts = channel.topic.split("/")
        if len(parts) > 2 and parts[0] == ROOT:
            return parts[1]
    return None


MISSION = "mission"
VIEW = "view"
FOREIGN = "foreign"


def expected_type(mission: str, topic: str) -> type[msgspec.Struct] | None:
    """The message type a mission key carries in a recording (raw keys, logs, liveliness)."""
    found = message_type_of_key(mission, topic)
    if found is not None:
        return found
    if log_of_key(mission, topic) is not None:
        return LogRecord
    if alive_of_key(mission, topic) is not None:
        return LivelinessChange
    return None


@dataclass(frozen=True)
class ChannelKind:
    kind: str
    """:data:`MISSION`, :data:`VIEW` or :data:`FOREIGN`."""
    message_type: type[msgspec.Struct] | None = None
    reason: str = ""


def classify(recording: IndexedRecording, channel: Channel) -> ChannelKind:
    """Which kind ``channel`` is (see the module doc), with the reason if foreign."""
    schema = recording.schema_of(channel)
    if is_view_topic(channel.topic):
        return ChannelKind(VIEW)
    if recording.mission is None:
        return ChannelKind(FOREIGN, reason="no mission")
    wanted = expected_type(recording.mission, channel.topic)
    if wanted is None:
        return ChannelKind(FOREIGN, reason="not a key of the mission")
    if channel.message_encoding != "json":
        return ChannelKind(FOREIGN, reason=f"encoding {channel.message_encoding!r}")
    name = schema.name if schema is not None else ""
    if name != wanted.__name__:
        return ChannelKind(FOREIGN, reason=f"schema {name!r}, expected {wanted.__name__}")
    return ChannelKind(MISSION, wanted)


def foreign_note(
    recording: IndexedRecording, kinds: dict[int, ChannelKind], limit: int = 5
) -> str | None:
    """One line naming the foreign topics that are skipped, or None if there are none."""
    foreign = sorted(
        f"{recording.channels[cid].topic} ({k.reason})"
        for cid, k in kinds.items()
        if k.kind == FOREIGN
    )
    if not foreign:
        return None
    shown = ", ".join(foreign[:limit])
    more = f" and {len(foreign) - limit} more" if len(foreign) > limit else ""
    return f"{recording.path}: skipping {len(foreign)} foreign topic(s): {shown}{more}"


def classify_all(recording: IndexedRecording) -> dict[int, ChannelKind]:
    return {cid: classify(recording, ch) for cid, ch in recording.channels.items()}


def stream_messages(recording: IndexedRecording) -> Iterator[Message]:
    """Every message in file order (a plain stream read: the fastest)."""
    path = recording.path
    try:
        with open(path, "rb") as f:
            reader = StreamReader(f, record_size_limit=max(recording.size, 1 << 20))
            for record in reader.records:
                if isinstance(record, Message):
                    yield record
    except READ_ERRORS as exc:
        raise RecordingReadError(
            path, f"cannot be read to the end ({exc}); {RECOVER_HINT}"
        ) from None


def messages_in_time_order(
    recording: IndexedRecording, channel_ids: Iterable[int]
) -> Iterator[tuple[Channel, Message]]:
    """The messages of ``channel_ids`` in log-time order (the index of the file)."""
    wanted = set(channel_ids)
    topics = sorted({recording.channels[c].topic for c in wanted})
    if not topics:
        return
    try:
        with open(recording.path, "rb") as f:
            reader = SeekingReader(f, record_size_limit=max(recording.size, 1 << 20))
            for _schema, channel, message in reader.iter_messages(topics=topics):
                if channel.id in wanted:
                    yield channel, message
    except READ_ERRORS as exc:
        raise RecordingReadError(
            recording.path, f"cannot be read to the end ({exc}); {RECOVER_HINT}"
        ) from None
