"""A beacon's RSSI from a real radio's text lines (``python -m beacon --rssi-from FILE|-``).

:class:`LineRssiFeed` reads text lines ``<beacon-id> <rssi_dbm> [<stamp_s>]`` from one
stream (a serial port, a pipe, a file): every line is one reading, queued per beacon in
order and handed out when its stamp (mission time, seconds) has come, or at once
without a stamp; :class:`LineRssiSource` is one beacon's view of a feed (an
:class:`~beacon.rssi_source.RssiSource`). One stream can feed many beacons (one process
serving a group). Bad lines are dropped and counted by reason (:data:`LINE_REASONS`);
readings of ids no source was made for are counted per id.

Pass the feed a *binary* stream when the radio may send bytes that are not UTF-8: each
line is then decoded on its own and a bad one is counted (``decode``), where a text
stream would fail the whole read. ``beacon/scanners.py`` turns a Bluetooth scanner's
output into such lines.
"""

from __future__ import annotations

import math
import os
import stat
import threading
from collections import Counter, deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import IO

from beacon.rssi_source import RssiSourceError
from shared.keys import is_name
from shared.lifecycle import ClosedOnExit
from shared.radio import RSSI_MAX_DBM, RSSI_MIN_DBM

LINE_REASONS = (
    "decode",  # not UTF-8
    "too-long",  # longer than max_line_chars
    "fields",  # not two or three whitespace-separated fields
    "bad-id",  # the id is not 1-64 letters, digits, '_' or '-'
    "not-a-number",  # the RSSI does not parse as a number
    "non-finite",  # NaN or ±inf
    "out-of-range",  # outside [RSSI_MIN_DBM, RSSI_MAX_DBM]
    "unknown-id",  # a well-formed reading of a beacon this feed has no source for
    "bad-stamp",  # the stamp is not a finite number of seconds >= 0
    "stamp-order",  # the stamp is earlier than the beacon's previous one
)
"""The reasons a line is dropped, the keys of :attr:`LineRssiFeed.dropped`."""


@dataclass(frozen=True)
class Reading:
    """One line's reading: the RSSI and, if the line gave one, the mission time it is for."""

    rssi_dbm: float
    stamp_ns: int | None = None


class LineRssiFeed(ClosedOnExit):
    """Parses ``<beacon-id> <rssi_dbm> [<stamp_s>]`` lines from one stream for many beacons.

    Every line is one reading. Readings are queued per beacon in the order of the lines;
    :meth:`due` hands out, in order, those whose stamp (mission time, seconds) has come,
    and a reading without a stamp at once. A stamp that is negative, not finite, or
    earlier than the beacon's previous one is dropped and counted (``bad-stamp``,
    ``stamp-order``). Feed it lines yourself (:meth:`feed_line`, :meth:`feed`), or give it
    a stream to read until end of file: :meth:`pump` in the calling thread, or
    :meth:`start` in a reader thread of its own (then use it as a context manager, or
    call :meth:`close`). While ``max_pending`` readings wait, the reader waits too (a file
    is read no faster than it is published); ``follow``: at end of a regular file, wait
    for more lines (as ``tail -f``) instead of ending. Thread-safe.
    """

    def __init__(
        self,
        beacon_ids: Iterable[str] = (),
        *,
        max_line_chars: int = 256,
        max_pending: int = 100_000,
    ) -> None:
        self.max_line_chars = max_line_chars
        self.max_pending = max_pending
        self._lock = threading.Condition()
        self._queues: dict[str, deque[Reading]] = {}
        self._last_stamp: dict[str, int] = {}
        self._pending = 0
        self._dropped: Counter[str] = Counter()
        self._unknown: Counter[str] = Counter()
        self._accepted = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._finished = threading.Event()
        self._error: OSError | ValueError | None = None
        for ident in beacon_ids:
            self.register(ident)

    # --- beacons ------------------------------------------------------------------

    def register(self, beacon_id: str) -> None:
        """Accept readings of ``beacon_id`` from now on."""
        if not isinstance(beacon_id, str) or not is_name(beacon_id):
            raise RssiSourceError(
                f"beacon id {beacon_id!r}", "must be 1-64 letters, digits, '_' or '-'"
            )
        with self._lock:
            self._queues.setdefault(beacon_id, deque())

    def source(self, beacon_id: str) -> LineRssiSource:
        """The :class:`RssiSource` of one beacon of this feed (registers the id)."""
        return LineRssiSource(beacon_id, feed=self)

    @property
    def beacon_ids(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(self._queues)

    # --- input --------------------------------------------------------------------

    def feed_line(self, line: str | bytes | bytearray) -> str | None:
        """Parse and queue one line; the beacon id whose reading it was, or ``None`` if the
        line was blank or dropped (and counted)."""
        parsed = self._parse(line)
        if parsed is None:
            return None
        with self._lock:
            if isinstance(parsed, str):
                self._dropped[parsed] += 1
                return None
            ident, reading = parsed
            queue = self._queues.get(ident)
            if queue is None:
                self._dropped["unknown-id"] += 1
                self._unknown[ident] += 1
                return None
            if reading.stamp_ns is not None:
                if reading.stamp_ns < self._last_stamp.get(ident, 0):
                    self._dropped["stamp-order"] += 1
                    return None
                self._last_stamp[ident] = reading.stamp_ns
            queue.append(reading)
            self._pending += 1
            self._accepted += 1
        return ident

    def _parse(self, line: str | bytes | bytearray) -> tuple[str, Reading] | str | None:
        """``(id, reading)``, the reason to drop the line, or ``None`` for a blank line."""
        if isinstance(line, bytes | bytearray):
            try:
                line = bytes(line).decode("utf-8")
            except UnicodeDecodeError:
                return "decode"
        if len(line) > self.max_line_chars:
            return "too-long"
        fields = line.split()
        if not fields:
            return None
        if len(fields) not in (2, 3):
            return "fields"
        ident, text = fields[0], fields[1]
        if not is_name(ident):
            return "bad-id"
        value = _number(text)
        if value is None:
            return "not-a-number"
        if not math.isfinite(value):
            return "non-finite"
        if not RSSI_MIN_DBM <= value <= RSSI_MAX_DBM:
            return "out-of-range"
        if len(fields) == 2:
            return ident, Reading(value)
        stamp = _number(fields[2])
        if stamp is None or not (math.isfinite(stamp) and 0 <= stamp < _STAMP_MAX_S):
            return "bad-stamp"
        return ident, Reading(value, round(stamp * 1e9))

    def feed(self, lines: Iterable[str | bytes | bytearray]) -> int:
        """Parse every line; the number of readings accepted."""
        return sum(1 for line in lines if self.feed_line(line) is not None)

    def pump(self, stream: Iterable[str | bytes], follow: bool = False) -> int:
        """Read ``stream`` line by line until its end (with ``follow``, a regular file's
        end is waited past) or :meth:`close`; the number of readings accepted. An error
        reading the stream (``OSError``; ``ValueError`` for a text stream that is not
        UTF-8, or one closed under the reader) ends the pump and is kept in :attr:`error`."""
        accepted = 0
        try:
            for line in _lines(stream, follow, self._stop):
                self._wait_for_room()
                if self.feed_line(line) is not None:
                    accepted += 1
                if self._stop.is_set():
                    break
        except (OSError, ValueError) as exc:
            self._error = exc
        finally:
            self._finished.set()
        return accepted

    def _wait_for_room(self) -> None:
        with self._lock:
            while self._pending >= self.max_pending and not self._stop.is_set():
                self._lock.wait(0.1)

    def start(
        self, stream: IO[str] | IO[bytes] | Iterable[str | bytes], follow: bool = False
    ) -> LineRssiFeed:
        """Pump ``stream`` in a daemon reader thread; returns ``self``."""
        if self._thread is not None:
            raise RssiSourceError("LineRssiFeed.start", "already reading a stream")
        self._finished.clear()
        self._thread = threading.Thread(
            target=self.pump, args=(stream, follow), name="rssi-lines", daemon=True
        )
        self._thread.start()
        return self

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the reader thread after its current line (safe to call twice). A thread
        blocked on a stream that sends nothing ends when the stream is closed."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def wait_finished(self, timeout_s: float | None = None) -> bool:
        """Wait until the stream given to :meth:`start` or :meth:`pump` has ended."""
        return self._finished.wait(timeout_s)

    # --- output -------------------------------------------------------------------

    def due(self, beacon_id: str, t_s: float) -> list[Reading]:
        """The queued readings of ``beacon_id`` due at mission time ``t_s``, in order
        (handed out once)."""
        t_ns = round(t_s * 1e9)
        out: list[Reading] = []
        with self._lock:
            queue = self._queues.get(beacon_id)
            while queue and (queue[0].stamp_ns is None or queue[0].stamp_ns <= t_ns):
                out.append(queue.popleft())
            if out:
                self._pending -= len(out)
                self._lock.notify_all()
        return out

    def take(self, beacon_id: str) -> float | None:
        """The oldest queued reading of ``beacon_id`` whatever its stamp, or ``None``."""
        with self._lock:
            queue = self._queues.get(beacon_id)
            if not queue:
                return None
            self._pending -= 1
            self._lock.notify_all()
            return queue.popleft().rssi_dbm

    @property
    def pending(self) -> int:
        """Readings queued and not yet handed out."""
        with self._lock:
            return self._pending

    @property
    def drained(self) -> bool:
        """The stream has ended and every reading of it was handed out."""
        return self.finished and self.pending == 0

    @property
    def dropped(self) -> dict[str, int]:
        """Lines dropped, by reason (:data:`LINE_REASONS`)."""
        with self._lock:
            return dict(self._dropped)

    @property
    def unknown_ids(self) -> dict[str, int]:
        """Well-formed readings of ids without a source, per id."""
        with self._lock:
            return dict(self._unknown)

    @property
    def accepted(self) -> int:
        with self._lock:
            return self._accepted

    @property
    def finished(self) -> bool:
        """Whether the stream has ended (or failed: see :attr:`error`)."""
        return self._finished.is_set()

    @property
    def error(self) -> OSError | ValueError | None:
        """The stream's error, if reading it failed."""
        return self._error


_STAMP_MAX_S = 9.2e9
"""Stamps are int64 nanoseconds: below 2**63 ns."""


def _number(text: str) -> float | None:
    """``float(text)``, or None if it is not a number as a radio writes one (float()
    also takes ``-5_0``)."""
    if "_" in text:
        return None
    try:
        return float(text)
    except ValueError:
        return None


def _lines(
    stream: Iterable[str | bytes], follow: bool, stop: threading.Event
) -> Iterator[str | bytes]:
    """The lines of ``stream``; with ``follow`` and a regular file, more as they come."""
    yield from stream
    fileno = getattr(stream, "fileno", None)
    if not follow or fileno is None or not stat.S_ISREG(os.fstat(fileno()).st_mode):
        return
    readline = stream.readline  # type: ignore[attr-defined]
    while not stop.wait(FOLLOW_POLL_S):
        while line := readline():
            yield line


FOLLOW_POLL_S = 0.1
"""With ``follow``: how often the end of a file is looked past."""


class LineRssiSource(ClosedOnExit):
    """One beacon's readings from a line stream (see :class:`LineRssiFeed`).

    ``LineRssiSource(beacon_id, stream)`` reads a stream of its own in a reader thread
    (close it, or use it as a context manager); ``LineRssiSource(beacon_id, feed=feed)``
    (or ``feed.source(beacon_id)``) shares a feed with other beacons. ``read`` returns the
    oldest reading due, or ``None``; :meth:`due` every reading due.
    """

    def __init__(
        self,
        beacon_id: str,
        stream: IO[str] | IO[bytes] | Iterable[str | bytes] | None = None,
        *,
        feed: LineRssiFeed | None = None,
    ) -> None:
        if (stream is None) == (feed is None):
            raise RssiSourceError("LineRssiSource", "give exactly one of stream or feed")
        self.beacon_id = beacon_id
        self._owns_feed = feed is None
        self.feed = feed if feed is not None else LineRssiFeed()
        self.feed.register(beacon_id)
        if stream is not None:
            self.feed.start(stream)
        self._held: deque[Reading] = deque()

    def read(self, t_s: float) -> float | None:
        if not self._held:
            self._held.extend(self.feed.due(self.beacon_id, t_s))
        return self._held.popleft().rssi_dbm if self._held else None

    def due(self, t_s: float) -> list[Reading]:
        """Every reading due at mission time ``t_s``, in order."""
        held, self._held = list(self._held), deque()
        return held + self.feed.due(self.beacon_id, t_s)

    @property
    def dropped(self) -> dict[str, int]:
        """The feed's dropped lines, by reason."""
        return self.feed.dropped

    def close(self) -> None:
        """Stop the reader thread of a stream this source owns (a shared feed is left
        to its owner)."""
        if self._owns_feed:
            self.feed.close()
