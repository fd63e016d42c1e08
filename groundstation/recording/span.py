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
"""

from __future__ import annotations

from collections.abc import Sequence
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
