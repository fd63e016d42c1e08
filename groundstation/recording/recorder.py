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
- ``log_time`` = when the recorder took the sample (mission clock, ns);
- ``publish_time`` = the sample's own ``stamp_ns``.

A payload that does not decode as its key's type, or a key outside the mission's
schema, is not written: it is counted per reason and logged once per kind. Stopping
(``stop()``, or leaving the ``with`` block) undeclares the subscribers; the threads
write what is still queued, then the file is finished. SIGINT and SIGTERM stop
``run_recorder`` this way.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from types import TracebackType
from typing import Any

import msgspec
import zenoh
import zenoh.ext

from groundstation.recording.metadata import write_header
from groundstation.recording.reading import RECORDER_METADATA
from groundstation.recording.sinks import SinkOptions, open_sink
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
from shared.session import ZenohOptions, open_session

_log = logging.getLogger("rangecover.recorder")

RECORDER_ROLE = "recorder"
DEFAULT_CAPACITY = 1 << 16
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
        self._last_truth: dict[str, tuple[int, bytes]] = {}
        """The newest payload recorded on each ``truth/drone/<id>`` key: a restarted
        drone asks for it (``get``) to resume from where its vehicle is."""

    # -- lifecycle ---------------------------------------------------------------------
    def start(self) -> None:
        data = zenoh.ext.declare_advanced_subscriber(
            self.session,
            mission_all(self.mission),
            zenoh.handlers.FifoChannel(self.capacity),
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
        if message_type is Truth and "/truth/drone/" in key:
            # The newest by stamp: a sample recovered from the drone's cache after a cut
            # link arrives after newer ones.
            newest = self._last_truth.get(key)
            if newest is None or stamp >= newest[0]:
                self._last_truth[key] = (stamp, payload)
        with self._lock:
            self.sink.write(key, message_type, payload, self.clock.stamp_ns(), stamp)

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
        with self._lock:
            self.sink.write(key, LivelinessChange, encode(change), now, now)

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
) -> int:
    """Record ``mission`` to ``out`` until SIGINT/SIGTERM; 0 on a clean stop."""
    check_name("mission", mission)
    clock = clock or MissionClock(time.time_ns())
    camera_fov = _camera_fov(scenario)
    stop = threading.Event()
    with stop_on_signals(stop):
        die_with_parent(parent_pid)
        sink_cm = open_sink(out, mission=mission, options=sink_options, camera_fov_rad=camera_fov)
        with (
            open_session(zenoh) as session,
            sink_cm as sink,
            process_logging(session, mission, RECORDER_ROLE, ident, clock) as log,
        ):
            write_header(
                sink,
                mission,
                scenario,
                zenoh,
                epoch_ns=clock.epoch_ns,
                time_scale=clock.time_scale,
                log_time=clock.stamp_ns(),
            )
            recorder = Recorder(session, mission, sink, clock, ident=ident, on_error=stop)
            with recorder:
                log.info(f"recording {mission_all(mission)} to {out}")
                while not stop.wait(0.5):  # a timeout: see stop_on_signals
                    pass
            if recorder.failure is not None:
                log.error(f"stopped because {recorder.failure}")
            sink.add_metadata(
                RECORDER_METADATA, {k: str(v) for k, v in sorted(recorder.dropped.items())}
            )
    summary = msgspec.json.encode(
        {"messages": sink.messages, "topics": len(sink.topics()), "dropped": recorder.dropped}
    ).decode()
    print(f"recorder: finished {out}: {summary}", file=sys.stderr)
    return 1 if recorder.failed else 0


def _camera_fov(scenario: Path | None) -> float:
    """φ for the camera footprint view: the scenario's, else π/2 (the paper's)."""
    if scenario is None:
        return math.pi / 2
    from shared.scenario import load_scenario

    return load_scenario(scenario).drone.camera_fov_rad
