"""Where a beacon's RSSI readings come from: the radio model, or a real radio's text lines.

A source answers ``read(t_s) -> float | None``: the RSSI (dBm) the drone's radio measures
from this beacon at mission time ``t_s``, or ``None`` when there is no new reading.

- :class:`SimulatedRssi` computes it with the beacon's simulated channel
  (:mod:`shared.channel`: eq. (4), offsets, shadowing, fading, loss, quantisation) at the
  3D distance between the beacon (on the ground, at its :mod:`beacon.motion` position) and
  the drone's true pose, seeded.
- :class:`LineRssiFeed` reads text lines ``<beacon-id> <rssi_dbm>`` from one stream (a
  serial port, a pipe, a file) and keeps the newest unread reading of each beacon it
  knows; :class:`LineRssiSource` is one beacon's view of a feed. One stream can feed many
  beacons (one process serving a group). Bad lines are dropped and counted by reason
  (:data:`LINE_REASONS`); readings of ids no source was made for are counted per id.

Pass the feed a *binary* stream when the radio may send bytes that are not UTF-8: each
line is then decoded on its own and a bad one is counted (``decode``), where a text
stream would fail the whole read.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Callable, Iterable
from types import TracebackType
from typing import IO, Protocol

import numpy as np

from beacon.motion import Motion
from shared.channel import BeaconChannel
from shared.errors import RangecoverError
from shared.keys import is_name
from shared.radio import RSSI_MAX_DBM, RSSI_MIN_DBM, RadioModel
from shared.scenario import RadioConfig

DronePosition = tuple[float, float, float]

LINE_REASONS = (
    "decode",  # not UTF-8
    "too-long",  # longer than max_line_chars
    "fields",  # not exactly two whitespace-separated fields
    "bad-id",  # the id is not 1-64 letters, digits, '_' or '-'
    "not-a-number",  # the RSSI does not parse as a number
    "non-finite",  # NaN or ±inf
    "out-of-range",  # outside [RSSI_MIN_DBM, RSSI_MAX_DBM]
    "unknown-id",  # a well-formed reading of a beacon this feed has no source for
)
"""The reasons a line is dropped, the keys of :attr:`LineRssiFeed.dropped`."""


class RssiSourceError(RangecoverError, ValueError):
    """A source or feed was built or used wrongly (a bad beacon id, two streams)."""

    def __init__(self, what: str, rule: str) -> None:
        self.what = what
        self.rule = rule
        super().__init__(f"{what}: {rule}")


class RssiSource(Protocol):
    """A beacon's RSSI readings."""

    def read(self, t_s: float) -> float | None: ...


class SimulatedRssi:
    """The RSSI the drone's radio would measure now: the beacon's channel
    (:class:`shared.channel.BeaconChannel`: eq. (4) plus what ``[radio]`` adds) at the 3D
    distance between the beacon (on the ground, at its :mod:`beacon.motion` position) and
    the drone's true pose.

    ``drone_position()`` returns the drone's true ``(x, y, z)``, or ``None`` while it is
    unknown (then ``read`` returns ``None``). Readings the channel loses, readings below
    ``sensitivity_dbm`` (not heard), readings above :data:`shared.radio.RSSI_MAX_DBM` and
    drone positions that are not finite give ``None`` and are counted (``lost``,
    ``below-sensitivity``, ``out-of-range``, ``drone-position``) in :attr:`dropped`.
    Build one with :meth:`for_beacon` (the channel of a scenario's beacon), or from a
    plain :class:`~shared.radio.RadioModel` (the paper's channel).
    """

    def __init__(
        self,
        model: RadioModel | BeaconChannel,
        motion: Motion,
        rng: np.random.Generator,
        drone_position: Callable[[], DronePosition | None],
        *,
        sensitivity_dbm: float = RSSI_MIN_DBM,
    ) -> None:
        if isinstance(model, RadioModel):
            radio = RadioConfig(
                tx_power_dbm=model.tx_power_dbm,
                path_loss_exponent=model.path_loss_exponent,
                shadowing_sigma_db=model.shadowing_sigma_db,
            )
            model = BeaconChannel(radio, 0, 0)
        self.channel = model
        self.motion = motion
        self.rng = rng
        self.drone_position = drone_position
        self.sensitivity_dbm = max(
            float(sensitivity_dbm), model.config.sensitivity_dbm, RSSI_MIN_DBM
        )
        self.dropped: Counter[str] = Counter()

    @classmethod
    def for_beacon(
        cls,
        radio: RadioConfig,
        seed: int,
        index: int,
        motion: Motion,
        drone_position: Callable[[], DronePosition | None],
    ) -> SimulatedRssi:
        """The source of the scenario's beacon number ``index`` (0-based), seeded from
        the mission seed: the same in ``simulate`` and in the beacon processes."""
        channel = BeaconChannel(radio, seed, index)
        return cls(channel, motion, np.random.default_rng([seed, index]), drone_position)

    def read(self, t_s: float) -> float | None:
        pose = self.drone_position()
        if pose is None:
            return None
        x, y, z = pose
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.dropped["drone-position"] += 1
            return None
        rssi = self.channel.read((x, y, z), self.motion.position(t_s), self.rng)
        if rssi is None:
            self.dropped["lost"] += 1
            return None
        if rssi < self.sensitivity_dbm:
            self.dropped["below-sensitivity"] += 1
            return None
        if rssi > RSSI_MAX_DBM:
            self.dropped["out-of-range"] += 1
            return None
        return rssi


class LineRssiFeed:
    """Parses ``<beacon-id> <rssi_dbm>`` lines from one stream for many beacons.

    Feed it lines yourself (:meth:`feed_line`, :meth:`feed`), or give it a stream to read
    until end of file: :meth:`pump` in the calling thread, or :meth:`start` in a reader
    thread of its own (then use it as a context manager, or call :meth:`close`). Readings
    are kept per beacon, newest only: :meth:`take` returns the newest reading not yet
    taken and forgets it; a reading replaced before it was taken is counted in
    :attr:`superseded`. Thread-safe.
    """

    def __init__(self, beacon_ids: Iterable[str] = (), *, max_line_chars: int = 256) -> None:
        self.max_line_chars = max_line_chars
        self._lock = threading.Lock()
        self._latest: dict[str, float | None] = {}
        self._dropped: Counter[str] = Counter()
        self._unknown: Counter[str] = Counter()
        self._accepted = 0
        self._superseded = 0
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
            self._latest.setdefault(beacon_id, None)

    def source(self, beacon_id: str) -> LineRssiSource:
        """The :class:`RssiSource` of one beacon of this feed (registers the id)."""
        return LineRssiSource(beacon_id, feed=self)

    @property
    def beacon_ids(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(self._latest)

    # --- input --------------------------------------------------------------------

    def feed_line(self, line: str | bytes | bytearray) -> str | None:
        """Parse one line; the beacon id whose reading it was, or ``None`` if the line
        was blank or dropped (and counted)."""
        parsed = self._parse(line)
        if parsed is None:
            return None
        with self._lock:
            if isinstance(parsed, str):
                self._dropped[parsed] += 1
                return None
            ident, value = parsed
            if ident not in self._latest:
                self._dropped["unknown-id"] += 1
                self._unknown[ident] += 1
                return None
            if self._latest[ident] is not None:
                self._superseded += 1
            self._latest[ident] = value
            self._accepted += 1
        return ident

    def _parse(self, line: str | bytes | bytearray) -> tuple[str, float] | str | None:
        """``(id, rssi)``, the reason to drop the line, or ``None`` for a blank line."""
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
        if len(fields) != 2:
            return "fields"
        ident, text = fields
        if not is_name(ident):
            return "bad-id"
        try:
            value = float(text)
        except ValueError:
            return "not-a-number"
        if "_" in text:  # float() takes "-5_0"; a radio does not mean it
            return "not-a-number"
        if not math.isfinite(value):
            return "non-finite"
        if not RSSI_MIN_DBM <= value <= RSSI_MAX_DBM:
            return "out-of-range"
        return ident, value

    def feed(self, lines: Iterable[str | bytes | bytearray]) -> int:
        """Parse every line; the number of readings accepted."""
        return sum(1 for line in lines if self.feed_line(line) is not None)

    def pump(self, stream: Iterable[str | bytes]) -> int:
        """Read ``stream`` line by line until its end (or :meth:`close`); the number of
        readings accepted. An error reading the stream (``OSError``; ``ValueError`` for a
        text stream that is not UTF-8, or one closed under the reader) ends the pump and
        is kept in :attr:`error`."""
        accepted = 0
        try:
            for line in stream:
                if self.feed_line(line) is not None:
                    accepted += 1
                if self._stop.is_set():
                    break
        except (OSError, ValueError) as exc:
            self._error = exc
        finally:
            self._finished.set()
        return accepted

    def start(self, stream: IO[str] | IO[bytes] | Iterable[str | bytes]) -> LineRssiFeed:
        """Pump ``stream`` in a daemon reader thread; returns ``self``."""
        if self._thread is not None:
            raise RssiSourceError("LineRssiFeed.start", "already reading a stream")
        self._finished.clear()
        self._thread = threading.Thread(
            target=self.pump, args=(stream,), name="rssi-lines", daemon=True
        )
        self._thread.start()
        return self

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the reader thread after its current line (safe to call twice). A thread
        blocked on a stream that sends nothing ends when the stream is closed."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def __enter__(self) -> LineRssiFeed:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def wait_finished(self, timeout_s: float | None = None) -> bool:
        """Wait until the stream given to :meth:`start` or :meth:`pump` has ended."""
        return self._finished.wait(timeout_s)

    # --- output -------------------------------------------------------------------

    def take(self, beacon_id: str) -> float | None:
        """The newest reading of ``beacon_id`` not yet taken, or ``None``."""
        with self._lock:
            value = self._latest.get(beacon_id)
            if value is not None:
                self._latest[beacon_id] = None
            return value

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
    def superseded(self) -> int:
        """Readings replaced by a newer one before they were taken."""
        with self._lock:
            return self._superseded

    @property
    def finished(self) -> bool:
        """Whether the stream has ended (or failed: see :attr:`error`)."""
        return self._finished.is_set()

    @property
    def error(self) -> OSError | ValueError | None:
        """The stream's error, if reading it failed."""
        return self._error


class LineRssiSource:
    """One beacon's readings from a line stream (see :class:`LineRssiFeed`).

    ``LineRssiSource(beacon_id, stream)`` reads a stream of its own in a reader thread
    (close it, or use it as a context manager); ``LineRssiSource(beacon_id, feed=feed)``
    (or ``feed.source(beacon_id)``) shares a feed with other beacons. ``read`` returns the
    newest reading not yet read, or ``None``.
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

    def read(self, t_s: float) -> float | None:
        return self.feed.take(self.beacon_id)

    @property
    def dropped(self) -> dict[str, int]:
        """The feed's dropped lines, by reason."""
        return self.feed.dropped

    def close(self) -> None:
        """Stop the reader thread of a stream this source owns (a shared feed is left
        to its owner)."""
        if self._owns_feed:
            self.feed.close()

    def __enter__(self) -> LineRssiSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
