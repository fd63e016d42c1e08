"""``python -m groundstation recover IN OUT``: a truncated recording made whole.

A recorder killed mid-chunk leaves a file with no footer and no summary; the indexed
readers (ours, Foxglove's) refuse it. A stream read of it still yields every record of
every *complete* chunk (mcap's ``StreamReader``), then fails on the cut one. :func:`recover`
copies those records — schemas, channels, messages (log and publish times, sequence
numbers kept), metadata, attachments — into a new, finished and indexed file, and says
how many messages it saved and where the input stopped being readable. A complete
input is copied whole. OUT is written beside its final name and renamed at the end, so
a failed recovery never leaves a half file under that name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType

from groundstation.recording.mcap_writer import StreamingWriter
from groundstation.recording.reading import READ_ERRORS, RecordingReadError, check_magic
from groundstation.recording.writer import DEFAULT_CHUNK_SIZE, LIBRARY, PROFILE, RecordingError


@dataclass
class RecoverReport:
    source: Path
    target: Path
    messages: int = 0
    schemas: int = 0
    channels: int = 0
    metadata: int = 0
    attachments: int = 0
    complete: bool = False
    """The input had its footer: nothing was cut."""
    stopped_at: int | None = None
    """Byte offset where reading the input stopped (a cut or damaged record)."""
    reason: str = ""

    def summary(self) -> str:
        state = (
            "the input was complete"
            if self.complete
            else f"the input stops being readable at byte {self.stopped_at} ({self.reason})"
        )
        return (
            f"recovered {self.messages} messages on {self.channels} channels"
            f" ({self.schemas} schemas, {self.metadata} metadata, {self.attachments} attachments)"
            f" from {self.source} into {self.target}; {state}"
        )


class _Copier:
    """Re-registers schemas and channels in a new writer, mapping old ids to new ones."""

    def __init__(self, writer: StreamingWriter, report: RecoverReport) -> None:
        self.writer = writer
        self.report = report
        self.schemas: dict[int, int] = {0: 0}
        self.channels: dict[int, int] = {}
        self.channel_schema: dict[int, int] = {}
        self.pending_channels: dict[int, Channel] = {}

    def schema(self, record: Schema) -> None:
        if record.id in self.schemas:
            return  # repeated in the summary section
        self.schemas[record.id] = self.writer.register_schema(
            name=record.name, encoding=record.encoding, data=record.data
        )
        self.report.schemas += 1

    def channel(self, record: Channel) -> None:
        if record.id in self.channels:
            return
        if record.schema_id not in self.schemas:
            self.pending_channels[record.id] = record  # its schema comes later (rare)
            return
        self.channels[record.id] = self.writer.register_channel(
            topic=record.topic,
            message_encoding=record.message_encoding,
            schema_id=self.schemas[record.schema_id],
            metadata=dict(record.metadata),
        )
        self.report.channels += 1

    def message(self, record: Message) -> bool:
        cid = self.channels.get(record.channel_id)
        if cid is None and record.channel_id in self.pending_channels:
            self.channel(self.pending_channels.pop(record.channel_id))
            cid = self.channels.get(record.channel_id)
        if cid is None:
            return False  # a message whose channel was never seen: cannot be kept
        self.writer.add_message(
            channel_id=cid,
            log_time=record.log_time,
            data=record.data,
            publish_time=record.publish_time,
            sequence=record.sequence,
        )
        self.report.messages += 1
        return True


def recover(source: Path, target: Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE) -> RecoverReport:
    """Copy every readable record of ``source`` into a finished MCAP file ``target``."""
    source, target = Path(source), Path(target)
    size = check_magic(source)
    if target.exists() and target.resolve() == source.resolve():
        raise RecordingError(target, "OUT must not be the input file")
    report = RecoverReport(source, target)
    partial = target.with_name(target.name + ".partial")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        out = open(partial, "wb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(target, f"cannot be written: {exc.strerror}") from None
    try:
        with out, open(source, "rb") as f:
            writer = StreamingWriter(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            _copy(f, size, writer, report)
            writer.finish()
        os.replace(partial, target)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise RecordingError(target, f"cannot be written: {exc.strerror}") from None
    return report


def _copy(f: object, size: int, writer: StreamingWriter, report: RecoverReport) -> None:
    reader = StreamReader(f, validate_crcs=True, record_size_limit=size)  # type: ignore[arg-type]
    copier = _Copier(writer, report)
    started = False
    in_data = True
    try:
        for record in reader.records:
            if isinstance(record, Header):
                writer.start(profile=record.profile or PROFILE, library=record.library or LIBRARY)
                started = True
                continue
            if not started:
                writer.start(profile=PROFILE, library=LIBRARY)
                started = True
            if isinstance(record, Schema):
                copier.schema(record)
            elif isinstance(record, Channel):
                copier.channel(record)
            elif isinstance(record, Message):
                copier.message(record)
            elif isinstance(record, Metadata) and in_data:
                writer.add_metadata(name=record.name, data=dict(record.metadata))
                report.metadata += 1
            elif isinstance(record, Attachment) and in_data:
                writer.add_attachment(
                    create_time=record.create_time,
                    log_time=record.log_time,
                    name=record.name,
                    media_type=record.media_type,
                    data=record.data,
                )
                report.attachments += 1
            elif isinstance(record, DataEnd):
                in_data = False
            elif isinstance(record, Footer):
                report.complete = True
    except READ_ERRORS as exc:
        report.stopped_at = _position(f)
        report.reason = _reason(exc)
    if not started:
        writer.start(profile=PROFILE, library=LIBRARY)


def _position(f: object) -> int | None:
    tell = getattr(f, "tell", None)
    try:
        return int(tell()) if tell is not None else None
    except (OSError, ValueError):
        return None


def _reason(exc: BaseException) -> str:
    name = type(exc).__name__
    if name == "EndOfFile" or isinstance(exc, EOFError):
        return "the file ends inside a record: cut while it was written"
    text = str(exc) or name
    return f"{name}: {text}"


def run_recover(source: Path, target: Path) -> int:
    """The ``recover`` subcommand: 0 when at least one message was recovered, else 2."""
    report = recover(source, target)
    if report.messages == 0 and not report.complete:
        target.unlink(missing_ok=True)
        raise RecordingReadError(source, f"no complete chunk: nothing to recover ({report.reason})")
    print(report.summary())
    return 0
