"""One call to build the recorder's sink from its options.

    open_sink(out, mission=..., split_size_bytes=..., split_duration_s=...,
              flush_interval_s=0.5, foxglove=True, camera_fov_rad=...)

gives a :class:`~.writer.McapSink` (one file), or a :class:`~.split.SplittingSink`
(parts ``<stem>_000.mcap`` …) when a split limit is set, behind a
:class:`~.live.LiveSink` (a Foxglove WebSocket server) when ``live_port`` is set, wrapped
in a :class:`~.foxglove.FoxgloveSink` when ``foxglove`` is true. Every result has the
sink API (write, add_metadata, add_attachment, topics, finish, context manager).
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import dataclass
from pathlib import Path

from groundstation.recording.foxglove import FoxgloveSink, FoxgloveViews
from groundstation.recording.split import SplittingSink
from groundstation.recording.writer import DEFAULT_FLUSH_INTERVAL_S, McapSink, Sink
from shared.errors import RangecoverError

_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([KMGT]?)(i?B?)?\s*$", re.IGNORECASE)
_SIZE_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
_DURATION = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(ms|s|m|min|h)?\s*$", re.IGNORECASE)
_DURATION_UNITS = {"ms": 1e-3, "s": 1.0, "": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}


class SinkOptionError(RangecoverError):
    """A recording option (split size or duration, flush interval) cannot be used."""

    def __init__(self, flag: str, value: object, rule: str) -> None:
        super().__init__(f"{flag} {value!r}: {rule}")


def parse_size(text: str) -> int:
    """``"100M"``, ``"1.5GiB"``, ``"65536"`` -> bytes (binary units)."""
    match = _SIZE.match(text)
    if not match:
        raise SinkOptionError("--split-size", text, "must be a size such as 100M, 2G or 65536")
    value = float(match.group(1)) * _SIZE_UNITS[match.group(2).upper()]
    if value < 1:
        raise SinkOptionError("--split-size", text, "must be at least 1 byte")
    return int(value)


def parse_duration(text: str) -> float:
    """``"30s"``, ``"10m"``, ``"1h"``, ``"90"`` -> seconds."""
    match = _DURATION.match(text)
    if not match:
        raise SinkOptionError("--split-duration", text, "must be a duration such as 90s, 10m, 1h")
    seconds = float(match.group(1)) * _DURATION_UNITS[(match.group(2) or "").lower()]
    if not (math.isfinite(seconds) and seconds > 0):
        raise SinkOptionError("--split-duration", text, "must be > 0")
    return seconds


@dataclass(frozen=True)
class SinkOptions:
    split_size_bytes: int | None = None
    split_duration_s: float | None = None
    flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S
    foxglove: bool = True
    live_port: int | None = None
    """Serve the recording live on a Foxglove WebSocket server on this port (0: any)."""
    live_host: str = "127.0.0.1"


def add_sink_arguments(parser: argparse.ArgumentParser) -> None:
    """``--split-size``, ``--split-duration``, ``--flush-interval``, ``--no-foxglove``,
    ``--live``, ``--live-host``."""
    group = parser.add_argument_group("recording file")
    group.add_argument(
        "--split-size", default=None, metavar="SIZE", help="start a new file past SIZE (100M, 2G)"
    )
    group.add_argument(
        "--split-duration",
        default=None,
        metavar="DURATION",
        help="start a new file every DURATION of log time (90s, 10m, 1h)",
    )
    group.add_argument(
        "--flush-interval",
        type=float,
        default=DEFAULT_FLUSH_INTERVAL_S,
        metavar="S",
        help="close a chunk at least every S wall seconds: the most a crash loses (default 0.5)",
    )
    group.add_argument(
        "--no-foxglove", action="store_true", help="do not write the Foxglove view channels"
    )
    group.add_argument(
        "--live",
        type=int,
        default=None,
        metavar="PORT",
        help="also serve everything recorded live to Foxglove (WebSocket, ws://HOST:PORT)",
    )
    group.add_argument(
        "--live-host",
        default="127.0.0.1",
        metavar="HOST",
        help="the address the live server listens on (default 127.0.0.1; 0.0.0.0: all)",
    )


def sink_options_from_args(args: argparse.Namespace) -> SinkOptions:
    interval = args.flush_interval
    duration = args.split_duration
    if not (math.isfinite(interval) and interval > 0):
        raise SinkOptionError("--flush-interval", interval, "must be > 0 seconds")
    return SinkOptions(
        split_size_bytes=None if args.split_size is None else parse_size(args.split_size),
        split_duration_s=None if duration is None else parse_duration(duration),
        flush_interval_s=interval,
        foxglove=not args.no_foxglove,
        live_port=_live_port(args.live),
        live_host=args.live_host,
    )


def _live_port(port: int | None) -> int | None:
    if port is not None and not 0 <= port <= 65535:
        raise SinkOptionError("--live", port, "must be a TCP port, 0-65535")
    return port


def open_sink(
    out: Path,
    *,
    mission: str,
    options: SinkOptions | None = None,
    camera_fov_rad: float = math.pi / 2.0,
) -> Sink:
    """The recorder's sink for ``out`` (see the module doc)."""
    options = options or SinkOptions()
    sink: Sink
    if options.split_size_bytes is not None or options.split_duration_s is not None:
        sink = SplittingSink(
            out,
            split_size_bytes=options.split_size_bytes,
            split_duration_s=options.split_duration_s,
            flush_interval_s=options.flush_interval_s,
        )
    else:
        sink = McapSink(out, flush_interval_s=options.flush_interval_s)
    if options.live_port is not None:
        from groundstation.recording.live import LiveSink

        sink = LiveSink(sink, options.live_port, options.live_host)
    if options.foxglove:
        sink = FoxgloveSink(sink, FoxgloveViews(mission, camera_fov_rad))
    return sink


def live_server_of(sink: Sink) -> tuple[str, int] | None:
    """(host, port) of the live Foxglove server behind ``sink``, if it has one."""
    from groundstation.recording.live import LiveSink

    while sink is not None:
        if isinstance(sink, LiveSink):
            return sink.host, sink.port
        sink = getattr(sink, "inner", None)  # type: ignore[assignment]
    return None
