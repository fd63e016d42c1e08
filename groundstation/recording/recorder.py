"""The Zenoh side of the recorder: ``python -m groundstation record``.

:class:`Recorder` subscribes to everything a mission publishes (``rangecover/<m>/**``,
a zenoh-ext advanced subscriber: what a cached publisher — the drone's — sent while the
recorder was cut off is fetched from that publisher's cache once the link is back, and
arrives late, with a ``log_time`` after newer samples) and to its liveliness tokens
(with history, so tokens declared before it are recorded too). Zenoh's callbacks do no
work: samples wait in bounded FIFO channels, and the recorder's own threads take them
out, check them, and write them to an
:class:`~groundstation.recording.writer.McapSink`:

- topic = the key expression; schema = the key's message type (topics.py);
- ``log_time`` = when the recorder took the sample (wall clock, Unix ns: Foxglove shows
  the real date and time);
- ``publish_time`` = the wall-clock instant of the sample's own ``stamp_ns`` (the mission
  clock's epoch plus the stamp over the time scale), so ``log_time − publish_time`` is
  the delivery delay in wall time. Mission time stays in the messages (``stamp_ns``)
  and in the metadata (``epoch_ns``, ``time_scale``).

A payload that does not decode as its key's type, or a key outside the mission's
schema, is not written: it is counted per reason and logged once per kind. Stopping
(``stop()``, or leaving the ``with`` block) undeclares the subscribers; the threads
write what is still queued, then the file is finished. SIGINT and SIGTERM stop
``run_recorder`` (sessions.py) this way.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import Counter
from types import TracebackType
from typing import Any

import zenoh
import zenoh.ext

from groundstation.recording.topics import LivelinessChange, message_type_of_key
from groundstation.recording.writer import RecordingError, Sink
from shared.clock import FUTURE_LIMIT_NS, MissionClock
from shared.drops import DropLog
from shared.errors import MessageError
from shared.keys import (
    alive,
    alive_of_key,
    all_alive,
    all_truth_drones,
    check_name,
    mission_all,
)
from shared.lifecycle import Workers
from shared.messages import Message, Truth, decode, encode

_log = logging.getLogger("rangecover.recorder")

RECORDER_ROLE = "recorder"
DEFAULT_CAPACITY = 1 << 16
"""Samples a FIFO channel holds before Zenoh's thread waits for the recorder."""
HISTORY_MARGIN_S = 1.0
"""A session opened anew asks the caches for samples this much older than the last one
recorded."""


class Recorder:
    """Subscribes to a mission and writes every sample to ``sink`` (see module doc)."""

    def __init__(
        self,
        session: zenoh.Session,
        mission: str,
        sink: Sink,
        clock: MissionClock,
        *,
        ident: str = RECORDER_ROLE,
        capacity: int = DEFAULT_CAPACITY,
        on_error: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.mission = check_name("mission", mission)
        self.ident = check_name("id", ident)
        self.sink = sink
        self.clock = clock
        self.capacity = capacity
        self._drops = DropLog(_log)
        self.dropped: Counter[str] = self._drops.counts
        self.error: BaseException | None = None
        self.on_error = on_error
        """Set when writing fails (the recorder then only empties its channels) or a
        thread of the recorder dies."""
        self._lock = threading.Lock()
        self._types: dict[str, type[Message] | None] = {}
        self._subscribers: list[zenoh.Subscriber[Any] | zenoh.ext.AdvancedSubscriber[Any]] = []
        self._workers = Workers(on_error if on_error is not None else threading.Event(), _log)
        """The data, liveliness and truth threads; one that dies sets ``on_error``."""
        self._token: zenoh.LivelinessToken | None = None
        self._queryable: zenoh.Queryable[Any] | None = None
        self._newest: dict[str, int] = {}
        """The newest stamp recorded on each key."""
        self._horizon_ns = -1
        """Mission time plus FUTURE_LIMIT_NS when the clock was last read: a stamp up to
        it is no further ahead than the limit, without reading the clock per sample."""
        self._before: dict[str, int] = {}
        """``_newest`` when the session was last opened anew: a sample of a key stamped no
        later than this was recorded before (fetched again from a cache): skipped."""
        self._last_sample_s = time.monotonic()
        self._drones: set[str] = set()
        """The drones whose liveliness token this session sees."""
        self.repeated = 0
        """Samples skipped because they were recorded before a reopen (``_before``)."""
        self._last_truth: dict[str, tuple[int, bytes]] = {}
        """The newest payload recorded on each ``truth/drone/<id>`` key: a restarted
        drone asks for it (``get``) to resume from where its vehicle is."""

    # -- lifecycle ---------------------------------------------------------------------
    def start(self) -> None:
        # A recorder on a new file (started again after a crash, or late) asks the cached
        # publishers for all they hold (≤ 60 s wall, bounded in bytes: shared.cached): a
        # publisher that goes on publishing would otherwise show no gap to recover.
        # Not with `detect_late_publishers` (and the publishers' detection tokens): a
        # late subscriber so, beside 3 busy loops, lost the history of a publisher that
        # went on publishing in 4 of 30 runs (without, 0 of 30): zenoh-ext delivers its
        # live sample first and then drops the older ones its query brings.
        history = zenoh.ext.HistoryConfig()
        self._drones.clear()  # the liveliness history tells the new session's again
        if self._newest:
            # A session opened anew: its subscriber knows nothing of the cached publishers'
            # sequences, so it asks their caches for what they published since the last
            # sample recorded (and a second more); what was recorded already is skipped.
            self._before = dict(self._newest)
            age_s = time.monotonic() - self._last_sample_s + HISTORY_MARGIN_S
            history = zenoh.ext.HistoryConfig(max_age=age_s)
        data = zenoh.ext.declare_advanced_subscriber(
            self.session,
            mission_all(self.mission),
            zenoh.handlers.FifoChannel(self.capacity),
            history=history,
            # Samples of a cached publisher (the drone's) missed while cut off are
            # fetched from its cache once the heartbeat shows the gap.
            recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
        )
        live = self.session.liveliness().declare_subscriber(
            all_alive(self.mission), zenoh.handlers.FifoChannel(self.capacity), history=True
        )
        self._subscribers = [data, live]
        self._workers.start("recorder-data", self._drain, data.handler, self._on_sample)
        self._workers.start("recorder-liveliness", self._drain, live.handler, self._on_liveliness)
        self._queryable = self.session.declare_queryable(
            all_truth_drones(self.mission), zenoh.handlers.FifoChannel(256)
        )
        self._workers.start("recorder-truth", self._serve_truth, self._queryable.handler)
        # Declared last: whoever sees this token knows the recorder is listening.
        self._token = self.session.liveliness().declare_token(
            alive(self.mission, RECORDER_ROLE, self.ident)
        )

    def stop(self) -> None:
        """Undeclare everything; queued samples are still written. Idempotent."""
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        for sub in self._subscribers:
            sub.undeclare()
        self._subscribers = []
        if self._queryable is not None:
            self._queryable.undeclare()
            self._queryable = None
        self._workers.join()

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def fed(self, now_s: float, within_s: float) -> bool:
        """A sample was recorded within ``within_s`` of ``now_s`` (monotonic), or no
        drone is alive (a drone publishes its state every tick; beacons may be silent)."""
        return not self._drones or now_s - self._last_sample_s < within_s

    @property
    def failed(self) -> bool:
        """Writing failed, or a thread died (``failure`` says which)."""
        return self.error is not None or self._workers.failure is not None

    @property
    def failure(self) -> str | None:
        return self._workers.failure

    # -- work (on the recorder's own threads) ------------------------------------------
    def _drain(self, handler: Any, handle: Any) -> None:
        while True:
            try:
                sample = handler.recv()
            except zenoh.ZError:
                return  # undeclared and empty
            if self.error is not None:
                continue  # keep emptying the channel so Zenoh never waits on us
            try:
                handle(sample)
            except (OSError, RecordingError, ValueError) as exc:
                self.error = exc
                if self.on_error is not None:
                    self.on_error.set()
                print(f"recorder: cannot write {self.sink.path}: {exc}", file=sys.stderr)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if sample.kind != zenoh.SampleKind.PUT:
            self._drop(key, "delete")
            return
        try:
            message_type = self._types[key]
        except KeyError:
            message_type = self._types[key] = message_type_of_key(self.mission, key)
        if message_type is None:
            self._drop(key, "unknown-key")
            return
        payload = sample.payload.to_bytes()
        try:
            message = decode(message_type, payload)
        except MessageError as exc:
            self._drop(key, "decode", str(exc))
            return
        stamp: int = getattr(message, "stamp_ns", 0)
        if stamp > self._horizon_ns:
            self._horizon_ns = self.clock.stamp_ns() + FUTURE_LIMIT_NS
            if stamp > self._horizon_ns:
                # Recorded, it would stretch the mission's span; a drone truth would
                # also stay the newest that the recorder serves.
                self._drop(key, "future", f"stamp {stamp}")
                return
        before = self._before.get(key)
        if before is not None and stamp <= before:
            self.repeated += 1
            return
        if stamp > self._newest.get(key, -1):
            self._newest[key] = stamp
        self._last_sample_s = time.monotonic()
        if message_type is Truth and "/truth/drone/" in key:
            # The newest by stamp: a sample recovered from the drone's cache after a cut
            # link arrives after newer ones.
            newest = self._last_truth.get(key)
            if newest is None or stamp >= newest[0]:
                self._last_truth[key] = (stamp, payload)
        with self._lock:
            self.sink.write(
                key, message_type, payload, time.time_ns(), self.clock.wall_ns_at(stamp)
            )

    def _serve_truth(self, handler: Any) -> None:
        """Answer a ``get`` on ``truth/drone/…`` with the newest truth recorded there."""
        while True:
            try:
                query = handler.recv()
            except zenoh.ZError:
                return  # undeclared and empty
            with query:
                wanted = query.key_expr
                for key, (_, payload) in list(self._last_truth.items()):
                    if wanted.intersects(zenoh.KeyExpr(key)):
                        try:
                            query.reply(key, payload)
                        except zenoh.ZError:  # the querier is gone
                            break

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        who = alive_of_key(self.mission, key)
        if who is None:
            self._drop(key, "unknown-key")
            return
        now = self.clock.stamp_ns()
        up = sample.kind == zenoh.SampleKind.PUT
        if who[0] == "drone":
            if up:
                self._drones.add(who[1])
            else:
                self._drones.discard(who[1])
        change = LivelinessChange(role=who[0], id=who[1], alive=up, stamp_ns=now)
        wall = time.time_ns()
        with self._lock:
            self.sink.write(key, LivelinessChange, encode(change), wall, wall)

    def _drop(self, key: str, reason: str, detail: str = "") -> None:
        self._drops.drop(reason, key, detail)
