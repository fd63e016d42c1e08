"""``python -m groundstation record``: the recording's Zenoh sessions, one after the
other, and the one file a :class:`~groundstation.recording.recorder.Recorder` writes
what each of them hears into.

The first session is opened before the file (a configuration that cannot work writes
none); while a client reaches none of its routers it is tried again. Once a session has
heard a router or peer, ``reopen_after_s`` without one, or without a sample while a
drone is alive (supervisor.py), makes it be closed and a new one opened, recording on
into the same file.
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

import msgspec
import zenoh
from zenoh import Session as ZenohSession

from groundstation.recording.metadata import write_header
from groundstation.recording.reading import RECORDER_METADATA
from groundstation.recording.recorder import RECORDER_ROLE, Recorder
from groundstation.recording.sinks import SinkOptions, live_server_of, open_sink
from groundstation.recording.supervisor import REOPEN_AFTER_S, SilenceWatch, hears_anyone
from groundstation.recording.writer import Sink
from shared.clock import MissionClock
from shared.keys import check_name, mission_all
from shared.lifecycle import die_with_parent, stop_on_signals
from shared.logbus import process_logging
from shared.session import RouterUnreachable, SessionConfigError, ZenohOptions, open_session

_log = logging.getLogger("rangecover.recorder")

REOPEN_RETRY_S = 0.5
"""How often a session that could not be opened anew is tried again."""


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
    ``reopen_after_s``: once the session has heard a router or peer, this long without
    one, or without a sample while a drone is alive, makes it be closed and opened anew,
    recording on into the same file (supervisor.py); None: never."""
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
    silence: str = ""
    """Why the last session was closed: what it lacked for ``watch.after_s``."""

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
                    if self.watch is None:
                        continue
                    now = time.monotonic()
                    linked = hears_anyone(session)
                    fed = recorder.fed(now, self.watch.after_s)
                    if self.watch.silent(now, linked, fed):
                        self.silence = "a sample" if linked else "a router or peer"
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
                f"session opened anew ({self.reopened}): without {self.silence} for"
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
