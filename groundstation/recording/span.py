"""The span of a mission within its recording, from the drone's states (pure).

    start  the first state in a mode other than IDLE (the drone was started, whenever
           that was: by ``run`` at once, or by an operator minutes after bring-up)
    stop   the first state from the start to the end in ASCENDING or HOVERING (the
           strategy stopped over the centre)
    end    the first state with ``goal_reached`` from the start on; else the last state
           within ``duration_s`` of the start; else the last state. A group seen walking
           (a state FOLLOWING before the goal) is flown on to ``duration_s``, as
           ``simulate`` and ``run`` fly it (it may walk on after a stop): its end is the
           last state within ``duration_s``, and the goal is its goal

A recording whose drone never left IDLE has no start: its span runs from the first state
to the last, ``started`` false. Every time of a mission's result and analysis counts
from the start, as ``simulate`` (which starts at 0) counts it.

The span is only the drone's if every state on its key is: :func:`second_writer` says
where states cannot all come from one drone (a session of anyone on an open network may
put a well-formed ``DroneState`` there).
"""

from __future__ import annotations

import bisect
import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from drone.core import Mode

STOPPED_MODES = frozenset({Mode.ASCENDING, Mode.HOVERING})


@dataclass(frozen=True)
class MissionSpan:
    """Stamps (ns of mission time, as recorded) of the start, stop and end."""

    start_ns: int
    end_ns: int
    stop_ns: int | None
    goal: bool
    """The goal is reached at the end."""
    started: bool
    last_mode: str
    """The mode of the state at the end."""

    def seconds_from_start(self, stamp_ns: int) -> float:
        return (stamp_ns - self.start_ns) / 1e9


def mission_span(
    stamps_ns: Sequence[int],
    modes: Sequence[str],
    goals: Sequence[bool],
    duration_s: float | None,
) -> MissionSpan | None:
    """The span of the states ``(stamps_ns[i], modes[i], goals[i])`` (any order; ties keep
    their order); None without states. ``duration_s`` None: no limit."""
    if not stamps_ns:
        return None
    order = sorted(range(len(stamps_ns)), key=lambda i: stamps_ns[i])
    first = next((i for i in order if modes[i] != Mode.IDLE), order[0])
    start = stamps_ns[first]
    limit = None if duration_s is None else start + round(duration_s * 1e9)
    end_i = first
    stop: int | None = None
    goal = mobile = False
    for i in order:
        t = stamps_ns[i]
        if t < start:
            continue
        if limit is not None and t > limit:
            break
        end_i = i
        if stop is None and modes[i] in STOPPED_MODES:
            stop = t
        mobile = mobile or modes[i] == Mode.FOLLOWING
        if goals[i] and not mobile:
            goal = True
            break
    goal = goal or (mobile and bool(goals[end_i]))
    started = modes[first] != Mode.IDLE
    return MissionSpan(start, stamps_ns[end_i], stop, goal, started, str(modes[end_i]))


class OneWriter:
    """The states put on one drone's key, checked as they come (as published) for whether
    they can all be that drone's. A drone process publishes one state per control tick,
    its ticks on a grid of ``period_ns`` and its ``seq`` counting from 0, so in stamp
    order each state's seq exceeds the one before by at least 1 and at most the ticks
    between them, or is 0 (a drone process started anew). A state the same in every byte
    is one state, heard twice. A drone stamps a state with its tick's time and publishes it
    after the tick, so none comes stamped more than a tick after the mission clock."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self._stamps: list[int] = []
        self._rows: list[tuple[int, bytes]] = []
        """(seq, digest of the payload), in the order of ``_stamps``."""
        self.problem: str | None = None
        """The first reason found why the states cannot all be one drone's."""

    def add(self, stamp_ns: int, seq: int, payload: bytes, now_ns: int | None = None) -> str | None:
        """Take one state, heard at ``now_ns`` of mission time (None: not known);
        ``problem`` (also returned) once one is found."""
        if self.problem is not None:
            return self.problem
        if now_ns is not None and stamp_ns > now_ns + self.period_ns:
            self.problem = f"a state stamped {stamp_ns / 1e9:.3f} s came at {now_ns / 1e9:.3f} s"
            return self.problem
        digest = hashlib.blake2b(payload, digest_size=16).digest()
        i = bisect.bisect_left(self._stamps, stamp_ns)
        if i < len(self._stamps) and self._stamps[i] == stamp_ns:
            if self._rows[i] != (seq, digest):
                self.problem = (
                    f"two different states stamped {stamp_ns / 1e9:.3f} s"
                    f" (seq {self._rows[i][0]} and seq {seq})"
                )
            return self.problem
        if i > 0:
            self.problem = self._after(self._stamps[i - 1], self._rows[i - 1][0], stamp_ns, seq)
        if self.problem is None and i < len(self._stamps):
            self.problem = self._after(stamp_ns, seq, self._stamps[i], self._rows[i][0])
        self._stamps.insert(i, stamp_ns)
        self._rows.insert(i, (seq, digest))
        return self.problem

    def _after(self, t0: int, s0: int, t1: int, s1: int) -> str | None:
        ticks = max(1, (t1 - t0 + self.period_ns // 2) // self.period_ns)
        if s1 == 0 or 0 < s1 - s0 <= ticks:
            return None
        return (
            f"seq {s1} stamped {t1 / 1e9:.3f} s follows seq {s0} stamped {t0 / 1e9:.3f} s,"
            f" {ticks} control tick{'s' if ticks > 1 else ''} later"
        )


def second_writer(states: Iterable[tuple[int, int, bytes]], period_ns: int) -> str | None:
    """Why the states ``(stamp_ns, seq, payload)`` put on one drone's key cannot all be
    that drone's (:class:`OneWriter`); None when they can."""
    check = OneWriter(period_ns)
    # In stamp order: a drone process started anew is told by its seq 0 before its later
    # states, whatever order they were recorded in (after a cut, a cache's come late).
    for stamp_ns, seq, payload in sorted(states):
        if check.add(stamp_ns, seq, payload) is not None:
            break
    return check.problem
