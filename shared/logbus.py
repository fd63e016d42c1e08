"""Log lines of every process on the mission's key space: ``log/<role>/<id>``.

A process publishes each line as a :class:`shared.messages.LogRecord` (Foxglove's
levels, mission-time stamp), so the recorder writes it to MCAP and the Foxglove view
shows every process's log in one panel (``foxglove.Log``). Logging must never slow the
control loop: the publisher uses ``CongestionControl.DROP``.

Use either the publisher directly::

    logs = LogPublisher(session, mission, "drone", "d1", clock)
    logs.info("navigating to b03")

or route Python's :mod:`logging` through it: ``logging.getLogger().addHandler(
ZenohLogHandler(logs))``.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, Protocol

import zenoh

from shared.keys import log as log_key
from shared.messages import LogRecord, encode

DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5
MAX_TEXT = 65536


class _Clock(Protocol):
    def stamp_ns(self) -> int: ...


def level_of(levelno: int) -> int:
    """A :mod:`logging` level number as a Foxglove level."""
    if levelno >= logging.CRITICAL:
        return FATAL
    if levelno >= logging.ERROR:
        return ERROR
    if levelno >= logging.WARNING:
        return WARNING
    if levelno >= logging.INFO:
        return INFO
    return DEBUG


def log_record(
    role: str, ident: str, stamp_ns: int, level: int, message: str, file: str = "", line: int = 0
) -> LogRecord:
    return LogRecord(
        role=role,
        id=ident,
        stamp_ns=max(0, stamp_ns),
        level=min(max(level, 0), FATAL),
        message=message[:MAX_TEXT],
        file=file[:MAX_TEXT],
        line=max(line, 0),
    )


class LogPublisher:
    """Publishes one process's log lines on ``log/<role>/<id>``."""

    def __init__(
        self, session: zenoh.Session, mission: str, role: str, ident: str, clock: _Clock
    ) -> None:
        self.role = role
        self.ident = ident
        self.clock = clock
        self._session = session
        self._publisher: Any = session.declare_publisher(
            log_key(mission, role, ident), congestion_control=zenoh.CongestionControl.DROP
        )

    def log(self, level: int, message: str, file: str = "", line: int = 0) -> None:
        record = log_record(
            self.role, self.ident, self.clock.stamp_ns(), level, message, file, line
        )
        # Stamped at the source (not by a router on the way, whose one id for many
        # sources makes the recorder's advanced subscriber drop reordered samples).
        self._publisher.put(encode(record), timestamp=self._session.new_timestamp())

    def info(self, message: str) -> None:
        self.log(INFO, message)

    def warning(self, message: str) -> None:
        self.log(WARNING, message)

    def error(self, message: str) -> None:
        self.log(ERROR, message)

    def close(self) -> None:
        self._publisher.undeclare()


class ZenohLogHandler(logging.Handler):
    """A :mod:`logging` handler that publishes each record through a LogPublisher."""

    def __init__(self, publisher: LogPublisher, level: int = logging.INFO) -> None:
        super().__init__(level)
        self.publisher = publisher

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.publisher.log(
                level_of(record.levelno), self.format(record), record.pathname, record.lineno
            )
        except zenoh.ZError:
            self.handleError(record)


@contextmanager
def process_logging(
    session: zenoh.Session, mission: str, role: str, ident: str, clock: _Clock
) -> Iterator[logging.Logger]:
    """Route the ``rangecover`` loggers of this process to stderr and to
    ``log/<role>/<id>`` for as long as the block runs (then remove the Zenoh handler,
    before the session closes)."""
    root = logging.getLogger("rangecover")
    root.setLevel(logging.INFO)
    if not any(getattr(h, "_rangecover_stderr", False) for h in root.handlers):
        stderr = logging.StreamHandler(sys.stderr)
        stderr.setFormatter(logging.Formatter(f"{role} {ident}: %(message)s"))
        stderr._rangecover_stderr = True  # type: ignore[attr-defined]
        root.addHandler(stderr)
    publisher = LogPublisher(session, mission, role, ident, clock)
    handler = ZenohLogHandler(publisher)
    root.addHandler(handler)
    try:
        yield root.getChild(role)
    finally:
        root.removeHandler(handler)
        publisher.close()
