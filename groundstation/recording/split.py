"""A recording split over several MCAP files, by size and/or by duration.

:class:`SplittingSink` has the API of :class:`~.writer.McapSink` and writes parts
``<stem>_000.mcap``, ``<stem>_001.mcap``, … Each part is a complete, indexed MCAP file
that opens alone: it registers again the schemas and channels it uses. A part is closed
(summary written) just before the first message that would break its limit, and that
message opens the next part, so no message is lost or written twice at a split; each
channel's MCAP ``sequence`` numbers go on across parts, so a reader can check that.

- ``split_size_bytes``: a part is closed once its file holds at least this many bytes.
  The file grows a chunk at a time (``chunk_size``, or what ``flush_interval_s`` closed),
  so a part overshoots the limit by less than one chunk.
- ``split_duration_s``: a part is closed before the first message whose ``log_time`` is
  this much past the part's first message.

Metadata and attachments added before the first message (the recording's header: the
``rangecover`` metadata, the scenario file) are written again at the start of every
part; later ones go to the part that is open. Every part also carries a ``split``
metadata record: its index and the name of the part before it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.recording.writer import FinishOnExit, McapSink, RecordingError, SchemaSource

SPLIT_METADATA = "split"
_NS = 1_000_000_000
_SIZE_CHECK_EVERY = 64
"""Messages between two looks at the part's size on disk (a cheap overshoot)."""


def part_path(path: Path, index: int) -> Path:
    """``logs/fig5.mcap``, 3 -> ``logs/fig5_003.mcap``."""
    return path.with_name(f"{path.stem}_{index:03d}{path.suffix or '.mcap'}")


class SplittingSink(FinishOnExit):
    """A :class:`McapSink` that rolls over to a new part file (see the module doc)."""

    def __init__(
        self,
        path: Path,
        *,
        split_size_bytes: int | None = None,
        split_duration_s: float | None = None,
        **sink_options: Any,
    ) -> None:
        if split_size_bytes is not None and split_size_bytes <= 0:
            raise RecordingError(path, f"--split-size {split_size_bytes} must be > 0 bytes")
        if split_duration_s is not None and not split_duration_s > 0:
            raise RecordingError(path, f"--split-duration {split_duration_s} must be > 0 s")
        self.path = Path(path)
        self.split_size_bytes = split_size_bytes
        self.split_duration_ns = None if split_duration_s is None else round(split_duration_s * _NS)
        self._options = sink_options
        self._lock = threading.Lock()
        self._header: list[Callable[[McapSink], None]] = []
        """The header records, to add again to every part."""
        self.parts: list[Path] = []
        self.messages = 0
        self.finished = False
        self._part_first_log: int | None = None
        """The log time of the open part's first message (None: the part is empty)."""
        self._topics: set[str] = set()
        self._sink = self._open_part(first_sequences=None)

    @property
    def current(self) -> McapSink:
        return self._sink

    def _open_part(self, first_sequences: dict[str, int] | None) -> McapSink:
        index = len(self.parts)
        path = part_path(self.path, index)
        sink = McapSink(path, first_sequences=first_sequences, **self._options)
        for add in self._header:
            add(sink)
        previous = self.parts[-1].name if self.parts else ""
        sink.add_metadata(
            SPLIT_METADATA, {"index": str(index), "previous": previous, "base": self.path.name}
        )
        self.parts.append(path)
        self._part_first_log = None
        return sink

    def _due(self, log_time: int) -> bool:
        first = self._part_first_log
        if first is None:
            return False
        if self.split_duration_ns is not None and log_time - first >= self.split_duration_ns:
            return True
        return (
            self.split_size_bytes is not None
            and self._sink.messages % _SIZE_CHECK_EVERY == 0
            and self._sink.size_bytes >= self.split_size_bytes
        )

    def write(
        self,
        topic: str,
        schema_type: SchemaSource,
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None:
        with self._lock:
            if self.finished:
                raise RecordingError(self.path, f"already finished; cannot write {topic}")
            if self._due(log_time):
                sequences = self._sink.next_sequences()
                self._sink.finish()
                self._sink = self._open_part(sequences)
            self._sink.write(topic, schema_type, payload, log_time, publish_time)
            if self._part_first_log is None:
                self._part_first_log = log_time
            self.messages += 1
            self._topics.add(topic)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        with self._lock:
            if self.messages == 0:
                copy = dict(data)
                self._header.append(lambda sink: sink.add_metadata(name, copy))
            self._sink.add_metadata(name, data)

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int) -> None:
        with self._lock:
            if self.messages == 0:
                self._header.append(
                    lambda sink: sink.add_attachment(name, media_type, data, log_time)
                )
            self._sink.add_attachment(name, media_type, data, log_time)

    def topics(self) -> list[str]:
        with self._lock:
            return sorted(self._topics)

    def flush(self) -> None:
        self._sink.flush()

    def finish(self) -> None:
        with self._lock:
            if self.finished:
                return
            self.finished = True
            self._sink.finish()
