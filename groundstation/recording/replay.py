"""``python -m groundstation replay FILE.mcap [--rate R] [--topics KEY …] [--loop]``.

Republishes a recording's mission messages over Zenoh on their own keys, in log-time
order, keeping the original relative timing: message *i* goes out
``(log_time_i − log_time_0) / R`` after the first (like ``ros2 bag play``); ``--rate 0``
sends as fast as Zenoh takes them. Liveliness changes are replayed as liveliness tokens
(declared when the recording saw one appear, undeclared when it went away). Foxglove
view channels are not republished; foreign topics are skipped and named. ``--topics``
takes key expressions (``rangecover/fig5/beacon/*/rssi``). ``--loop`` starts over at the
end until SIGINT/SIGTERM. ``--delay S`` waits S wall seconds after the session opens
before the first message (default 0.5 s), so the links to the peers and their
subscriptions are up. A progress bar runs on stderr when it is a terminal.

:class:`Replayer` is the timing core, with the publishing functions handed in, so it
runs without Zenoh in tests.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from groundstation.recording.reading import (
    MISSION,
    VIEW,
    IndexedRecording,
    classify_all,
    foreign_note,
    messages_in_time_order,
    open_recording,
)
from groundstation.recording.topics import LivelinessChange
from shared.errors import MessageError, RangecoverError
from shared.lifecycle import stop_on_signals
from shared.messages import decode
from shared.session import ZenohOptions, open_session, zenoh_reason

_NS = 1_000_000_000
DEFAULT_DELAY_S = 0.5


class ReplayError(RangecoverError):
    """A replay option cannot be used with this file."""

    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"{what}: {reason}")


def _check_rate(rate: float) -> None:
    if not (math.isfinite(rate) and rate >= 0):
        raise ReplayError("--rate", f"{rate!r} must be a finite number >= 0")


@dataclass(frozen=True)
class Item:
    topic: str
    payload: bytes
    log_time: int
    liveliness: bool = False
    """A liveliness change (payload: LivelinessChange), replayed as a token."""


@dataclass
class ReplayStats:
    sent: int = 0
    tokens: int = 0
    bad: int = 0
    passes: int = 0
    max_late_ns: int = 0
    wall_s: float = 0.0


class Replayer:
    """Sends items at their recorded pace (``rate`` × real time; 0 = no waiting)."""

    def __init__(
        self,
        publish: Callable[[str, bytes], None],
        token: Callable[[str, bool], None],
        rate: float,
        stop: threading.Event,
        *,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        _check_rate(rate)
        self.publish = publish
        self.token = token
        self.rate = rate
        self.stop = stop
        self.clock_ns = clock_ns
        self.stats = ReplayStats()

    def play(self, items: Iterable[Item], progress: Callable[[int], None] | None = None) -> bool:
        """One pass over ``items``; False if ``stop`` was set before the end."""
        start_wall = self.clock_ns()
        first: int | None = None
        done = 0
        for item in items:
            if first is None:
                first = item.log_time
            if self.rate > 0:
                due = start_wall + round((item.log_time - first) / self.rate)
                while (remaining := due - self.clock_ns()) > 0:
                    if self.stop.wait(remaining / _NS):
                        return False
                self.stats.max_late_ns = max(self.stats.max_late_ns, -remaining)
            elif self.stop.is_set():
                return False
            self._send(item)
            done += 1
            if progress is not None and done % 64 == 0:
                progress(64)
        if progress is not None and done % 64:
            progress(done % 64)
        self.stats.passes += 1
        self.stats.wall_s += (self.clock_ns() - start_wall) / _NS
        return not self.stop.is_set()

    def _send(self, item: Item) -> None:
        if not item.liveliness:
            self.publish(item.topic, item.payload)
            self.stats.sent += 1
            return
        try:
            change = decode(LivelinessChange, item.payload)
        except MessageError:
            self.stats.bad += 1
            return
        self.token(item.topic, change.alive)
        self.stats.tokens += 1


def select_channels(
    recording: IndexedRecording, patterns: Sequence[str] | None
) -> tuple[dict[int, bool], str | None]:
    """The channel ids to replay (-> is liveliness) and the note on skipped topics."""
    kinds = classify_all(recording)
    chosen = {
        cid: kind.message_type is LivelinessChange
        for cid, kind in kinds.items()
        if kind.kind == MISSION
    }
    if patterns:
        exprs = []
        for pattern in patterns:
            try:
                exprs.append(zenoh.KeyExpr(pattern))
            except zenoh.ZError as exc:
                raise ReplayError(
                    f"--topics {pattern!r}", f"not a key expression: {zenoh_reason(exc)}"
                ) from None
        chosen = {
            cid: live
            for cid, live in chosen.items()
            if any(e.intersects(zenoh.KeyExpr(recording.channels[cid].topic)) for e in exprs)
        }
        if not chosen:
            known = sorted(
                recording.channels[c].topic for c, k in kinds.items() if k.kind == MISSION
            )
            shown = ", ".join(known[:5]) + (" …" if len(known) > 5 else "")
            raise ReplayError(
                f"--topics {' '.join(patterns)}",
                f"matches no mission topic of {recording.path} (topics: {shown or 'none'})",
            )
    return chosen, foreign_note(recording, kinds)


def items_of(recording: IndexedRecording, channels: dict[int, bool]) -> Iterator[Item]:
    for channel, message in messages_in_time_order(recording, channels):
        yield Item(channel.topic, message.data, message.log_time, channels[channel.id])


class _Zenoh:
    """Publishers and liveliness tokens, declared on first use."""

    def __init__(self, session: zenoh.Session, express: bool) -> None:
        self.session = session
        self.express = express
        self.publishers: dict[str, Any] = {}
        self.tokens: dict[str, Any] = {}

    def publish(self, topic: str, payload: bytes) -> None:
        publisher = self.publishers.get(topic)
        if publisher is None:
            publisher = self.publishers[topic] = self.session.declare_publisher(
                topic, congestion_control=zenoh.CongestionControl.BLOCK, express=self.express
            )
        publisher.put(payload)

    def token(self, topic: str, alive: bool) -> None:
        held = self.tokens.pop(topic, None)
        if held is not None:
            held.undeclare()
        if alive:
            self.tokens[topic] = self.session.liveliness().declare_token(topic)

    def drop_tokens(self) -> None:
        for token in self.tokens.values():
            token.undeclare()
        self.tokens.clear()

    def close(self) -> None:
        self.drop_tokens()
        for publisher in self.publishers.values():
            publisher.undeclare()
        self.publishers.clear()


def run_replay(
    path: Path,
    *,
    rate: float = 1.0,
    topics: Sequence[str] | None = None,
    loop: bool = False,
    zenoh_options: ZenohOptions | None = None,
    delay_s: float = DEFAULT_DELAY_S,
) -> int:
    """The ``replay`` subcommand (bad input raises RangecoverError: exit 2)."""
    _check_rate(rate)
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ReplayError("--delay", f"{delay_s!r} must be a finite number of seconds >= 0")
    recording = open_recording(path)
    channels, note = select_channels(recording, topics)
    if note:
        print(f"replay: {note}", file=sys.stderr)
    views = sum(1 for k in classify_all(recording).values() if k.kind == VIEW)
    if not channels:
        raise ReplayError(str(path), "has no mission topic to replay")
    total = sum(recording.channel_counts.get(cid, 0) for cid in channels)
    print(
        f"replay: {total} messages on {len(channels)} topics of mission {recording.mission}"
        f" at rate {rate:g}{' (as fast as possible)' if rate == 0 else ''}"
        + (f"; {views} Foxglove view topics not republished" if views else ""),
        file=sys.stderr,
    )
    stop = threading.Event()
    with stop_on_signals(stop), open_session(zenoh_options or ZenohOptions()) as session:
        out = _Zenoh(session, express=rate > 0)
        replayer = Replayer(out.publish, out.token, rate, stop)
        stop.wait(delay_s)
        try:
            while True:
                bar = _progress_bar(total, recording.path.name)
                try:
                    finished = replayer.play(
                        items_of(recording, channels), bar.update if bar else None
                    )
                finally:
                    if bar is not None:
                        bar.close()
                out.drop_tokens()
                if not (loop and finished):
                    break
        finally:
            out.close()
    s = replayer.stats
    print(
        f"replay: sent {s.sent} messages and {s.tokens} liveliness changes in {s.wall_s:.2f} s"
        f" ({s.passes} pass{'es' if s.passes != 1 else ''}"
        f"{', stopped' if stop.is_set() else ''}; latest send {s.max_late_ns / 1e6:.2f} ms late)",
        file=sys.stderr,
    )
    return 0


def _progress_bar(total: int, name: str) -> Any:
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="msg", desc=f"replay {name}", file=sys.stderr, leave=False)
