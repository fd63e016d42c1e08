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
``run_recorder`` this way.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sys
import threading
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import msgspec
import zenoh
import zenoh.ext
from zenoh import Session as ZenohSession

from groundstation.recording.metadata import write_header
from groundstation.recording.reading import RECORDER_METADATA
from groundstation.recording.sinks import SinkOptions, live_server_of, open_sink
from groundstation.recording.supervisor import REOPEN_AFTER_S, SilenceWatch, hears_anyone
from groundstation.recording.topics import LivelinessChange, message_type_of_key
from groundstation.recording.writer import RecordingError, Sink
from shared.clock import MissionClock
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
from shared.lifecycle import Workers, die_with_parent, stop_on_signals
from shared.logbus import process_logging
from shared.messages import Message, Truth, decode, encode
from shared.session import RouterUnreachable, SessionConfigError, ZenohOptions, open_session

_log = logging.getLogger("rangecover.recorder")

RECORDER_ROLE = "recorder"
DEFAULT_CAPACITY = 1 << 16
REOPEN_RETRY_S = 0.5
"""How often a session that could not be opened anew is tried again."""
HISTORY_MARGIN_S = 1.0
"""A session opened anew asks the caches for samples this much older than the last one
recorded."""
"""Samples a FIFO channel holds before Zenoh's thread waits for the recorder."""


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
        self._before: dict[str, int] = {}
        """``_newest`` when the session was last opened anew: a sample of a key stamped no
        later than this was recorded before (fetched again from a cache): skipped."""
        self._last_sample_s = time.monotonic()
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
        history = zenoh.ext.HistoryConfig()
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
        change = LivelinessChange(
            role=who[0], id=who[1], alive=sample.kind == zenoh.SampleKind.PUT, stamp_ns=now
        )
        wall = time.time_ns()
        with self._lock:
            self.sink.write(key, LivelinessChange, encode(change), wall, wall)

    def _drop(self, key: str, reason: str, detail: str = "") -> None:
        self._drops.drop(reason, key, detail)


def run_recorder(
    mission: str,
    out: Path,
    scenario: Path | None,
    zenoh: ZenohOptions,
    *,
    clock: MissionClock | None = None,
    parent_pid: int | None = None,
    ident: str = RECORDER_ROLE,
    sink_options: SinkOptions | None = None,
    overrides: Mapping[str, str] | None = None,
    reopen_after_s: float | None = REOPEN_AFTER_S,
) -> int:
    """Record ``mission`` to ``out`` until SIGINT/SIGTERM; 0 on a clean stop.
    ``overrides``: the flags that changed the mission, kept in the metadata.
    ``reopen_after_s``: once the session has heard a router or peer, a silence this long
    makes it be closed and opened anew, recording on into the same file (supervisor.py);
    None: never."""
    check_name("mission", mission)
    clock = clock or MissionClock(time.time_ns())
    camera_fov = _camera_fov(scenario)
    stop = threading.Event()
    watch = None if reopen_after_s is None else SilenceWatch(reopen_after_s, time.monotonic())
    with stop_on_signals(stop):
        die_with_parent(parent_pid)
        # The first session before the file: a configuration that cannot work writes none.
        first = _first_session(zenoh, stop)
        if first is None:
            print("recorder: stopped before any router answered; nothing recorded", file=sys.stderr)
            return 1
        session_cm, session = first
        try:
            sink_cm = open_sink(
                out, mission=mission, options=sink_options, camera_fov_rad=camera_fov
            )
        except BaseException:
            _close(session_cm)
            raise
        with sink_cm as sink:
            write_header(
                sink,
                mission,
                scenario,
                zenoh,
                epoch_ns=clock.epoch_ns,
                time_scale=clock.time_scale,
                log_time=time.time_ns(),
                overrides=overrides,
            )
            rounds = _Sessions(mission, out, sink, clock, ident, stop, watch)
            rounds.run(zenoh, session_cm, session)
            dropped = rounds.dropped()
            sink.add_metadata(RECORDER_METADATA, {k: str(v) for k, v in sorted(dropped.items())})
    print(f"recorder: finished {out}: {rounds.summary()}", file=sys.stderr)
    recorder = rounds.recorder
    return 1 if recorder is not None and recorder.failed else 0


@dataclass
class _Sessions:
    """The sessions of one recording, one after the other, and the one recorder that
    writes what each of them hears into the sink."""

    mission: str
    out: Path
    sink: Sink
    clock: MissionClock
    ident: str
    stop: threading.Event
    watch: SilenceWatch | None
    recorder: Recorder | None = None
    reopened: int = 0

    def run(
        self,
        zenoh: ZenohOptions,
        session_cm: contextlib.AbstractContextManager[ZenohSession],
        session: ZenohSession | None,
    ) -> None:
        """Record on ``session`` (opened by ``session_cm``), then on a session opened anew
        after each silence, until the stop."""
        while not self.stop.is_set():
            if session is None:
                try:
                    session_cm = open_session(zenoh)
                    session = session_cm.__enter__()
                except SessionConfigError as exc:
                    _log.warning(f"cannot open the session anew yet: {exc}")
                    self.stop.wait(REOPEN_RETRY_S)
                    continue
            try:
                self.record(session)
            finally:
                session = None
                _close(session_cm)
        if session is not None:  # stopped before recording began
            _close(session_cm)

    def dropped(self) -> Counter[str]:
        return Counter() if self.recorder is None else self.recorder.dropped

    def summary(self) -> str:
        """The figures of the recording, as one line of JSON (once the sink is closed)."""
        recorder = self.recorder
        return msgspec.json.encode(
            {
                "messages": self.sink.messages,
                "topics": len(self.sink.topics()),
                "dropped": self.dropped(),
                "reopened": self.reopened,
                "repeated": 0 if recorder is None else recorder.repeated,
            }
        ).decode()

    def record(self, session: ZenohSession) -> None:
        """Record on ``session`` until the stop, or until the watch finds it silent."""
        with process_logging(session, self.mission, RECORDER_ROLE, self.ident, self.clock) as log:
            recorder = self._recorder_on(session, log)
            with recorder:
                if self.reopened == 0:
                    log.info(f"recording {mission_all(self.mission)} to {self.out}")
                    if (live := live_server_of(self.sink)) is not None:
                        log.info(f"serving it live to Foxglove on ws://{live[0]}:{live[1]}")
                while not self.stop.wait(0.5):  # a timeout: see stop_on_signals
                    if self.watch is not None and self.watch.silent(
                        time.monotonic(), hears_anyone(session)
                    ):
                        break
            if recorder.failure is not None:
                log.error(f"stopped because {recorder.failure}")

    def _recorder_on(self, session: ZenohSession, log: logging.Logger) -> Recorder:
        if self.recorder is None:
            self.recorder = Recorder(
                session, self.mission, self.sink, self.clock, ident=self.ident, on_error=self.stop
            )
        else:
            self.recorder.session = session
            self.reopened += 1
            assert self.watch is not None
            log.warning(
                f"session opened anew ({self.reopened}): no router or peer for"
                f" {self.watch.after_s} s"
            )
        if self.watch is not None:
            self.watch.reopened(time.monotonic())
        return self.recorder


def _first_session(
    zenoh: ZenohOptions, stop: threading.Event
) -> tuple[contextlib.AbstractContextManager[ZenohSession], ZenohSession | None] | None:
    """The first session; while a client reaches none of its routers (a recorder restarted
    during a backhaul cut), tried again every ``REOPEN_RETRY_S`` until the stop (None)."""
    waited = False
    while True:
        session_cm = open_session(zenoh)
        try:
            return session_cm, session_cm.__enter__()
        except RouterUnreachable as exc:
            if not waited:
                _log.warning(f"{exc}; trying again every {REOPEN_RETRY_S} s")
                waited = True
        if stop.wait(REOPEN_RETRY_S):
            return None


def _close(session_cm: contextlib.AbstractContextManager[ZenohSession]) -> None:
    """Close a session; one whose peer is frozen may time out closing (``ZError`` after
    10 s, measured): it is given up all the same."""
    try:
        session_cm.__exit__(None, None, None)
    except zenoh.ZError as exc:
        _log.warning(f"closing the session: {exc}")


def _camera_fov(scenario: Path | None) -> float:
    """φ for the camera footprint view: the scenario's, else π/2 (the paper's)."""
    if scenario is None:
        return math.pi / 2
    from shared.scenario import load_scenario

    return load_scenario(scenario).drone.camera_fov_rad
