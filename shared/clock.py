"""The mission clock shared by every process of a mission, and deadline loops on it.

Mission time starts at an *epoch* (a wall-clock instant in Unix nanoseconds, chosen by
the launcher and passed to every child as ``--epoch-ns``) and runs ``time_scale`` times
faster than wall time (``--time-scale S``), so tests and demos can run faster than real
time while every process still agrees on what time it is. Stamps on the wire are
integer nanoseconds of mission time.

The wall clock is read once, when a :class:`MissionClock` is made, to place the epoch on
``time.monotonic_ns()``; from then on only the monotonic clock is used, so a wall-clock
step (NTP) during a mission cannot make time jump or run backwards.

:class:`DeadlineLoop` yields ticks at ``start + k·period`` of mission time: it sleeps on
a :class:`threading.Event` (set it to stop the loop at once), computes each deadline
from the tick index (``next += period``, never ``sleep(period)``), so it does not drift,
and counts the ticks it ran late and the ones it skipped.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from shared import stats
from shared.errors import RangecoverError

NS_PER_S = 1_000_000_000
FUTURE_LIMIT_NS = 2 * NS_PER_S
"""A sample stamped more than this (mission time) after the receiver's own mission clock
is dropped and counted: the mission's processes share one clock and a sender is at most a
tick or two ahead, while one sample stamped years ahead would stay the newest for ever."""


class ClockError(RangecoverError):
    """A mission clock setting cannot be used."""

    def __init__(self, what: str, value: object, rule: str) -> None:
        super().__init__(f"{what} = {value!r}: {rule}")


class MissionClock:
    """Mission time: ``(wall - epoch) · time_scale``, read from the monotonic clock."""

    def __init__(self, epoch_ns: int, time_scale: float = 1.0) -> None:
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ClockError("--time-scale", time_scale, "must be a finite number > 0")
        if epoch_ns < 0:
            raise ClockError("--epoch-ns", epoch_ns, "must be >= 0 (Unix nanoseconds)")
        self.epoch_ns = int(epoch_ns)
        self.time_scale = float(time_scale)
        wall = time.time_ns()
        mono = time.monotonic_ns()
        self._mono_epoch_ns = mono - (wall - self.epoch_ns)
        """The monotonic-clock reading at which mission time is zero."""

    @classmethod
    def starting_in(cls, lead_s: float = 0.0, time_scale: float = 1.0) -> MissionClock:
        """A clock whose mission time zero is ``lead_s`` wall seconds from now."""
        return cls(time.time_ns() + round(lead_s * NS_PER_S), time_scale)

    def now_ns(self) -> int:
        """Mission time now, in ns (negative before the epoch)."""
        return round((time.monotonic_ns() - self._mono_epoch_ns) * self.time_scale)

    def now_s(self) -> float:
        return self.now_ns() / NS_PER_S

    def stamp_ns(self) -> int:
        """Mission time now as a wire stamp (never negative)."""
        return max(0, self.now_ns())

    def monotonic_ns_at(self, mission_ns: int) -> int:
        """The ``time.monotonic_ns()`` reading at which mission time is ``mission_ns``."""
        return self._mono_epoch_ns + round(mission_ns / self.time_scale)

    def wall_ns_at(self, mission_ns: int) -> int:
        """The wall-clock instant (Unix ns) at which mission time is ``mission_ns``."""
        return self.epoch_ns + round(mission_ns / self.time_scale)

    def wall_s(self, mission_s: float) -> float:
        """How many wall seconds ``mission_s`` seconds of mission time take."""
        return mission_s / self.time_scale

    def wait_until(self, mission_ns: int, stop: threading.Event) -> bool:
        """Sleep until mission time ``mission_ns``; False if ``stop`` was set first."""
        while True:
            remaining = self.monotonic_ns_at(mission_ns) - time.monotonic_ns()
            if remaining <= 0:
                return not stop.is_set()
            if stop.wait(remaining / NS_PER_S):
                return False

    def to_argv(self) -> list[str]:
        """The flags that rebuild this clock in a child process."""
        return ["--epoch-ns", str(self.epoch_ns), "--time-scale", repr(self.time_scale)]


def add_clock_arguments(parser: argparse.ArgumentParser, *, time_scale: bool = True) -> None:
    """``--epoch-ns`` (and ``--time-scale`` unless the program defines its own)."""
    group = parser.add_argument_group("mission clock")
    group.add_argument(
        "--epoch-ns",
        type=int,
        default=None,
        metavar="NS",
        help="wall-clock instant (Unix ns) of mission time zero; default: when the program starts",
    )
    if time_scale:
        group.add_argument(
            "--time-scale",
            type=float,
            default=1.0,
            metavar="S",
            help="mission time runs S× wall time (default 1)",
        )


def clock_from_args(args: argparse.Namespace) -> MissionClock:
    epoch = args.epoch_ns if args.epoch_ns is not None else time.time_ns()
    return MissionClock(epoch, args.time_scale)


@dataclass(frozen=True)
class Tick:
    index: int
    """Tick number k: the tick's mission time is ``start_ns + k · period_ns``."""
    t_ns: int
    late_ns: int
    """Wall nanoseconds between the tick's deadline and the moment the loop woke."""


@dataclass
class LoopStats:
    """What a deadline loop observed; lateness in wall nanoseconds."""

    ticks: int = 0
    overruns: int = 0
    """Ticks whose work ended after the next deadline."""
    skipped: int = 0
    """Deadlines passed over because the loop was more than a period behind."""
    lateness_ns: list[int] = field(default_factory=list)
    """Wake-up lateness of the most recent ticks (bounded to ``keep`` entries)."""
    work_ns: list[int] = field(default_factory=list)
    """Wall time the body of each of the most recent ticks took (bounded likewise)."""
    keep: int = 100_000

    def record(self, late_ns: int) -> None:
        self.ticks += 1
        append_bounded(self.lateness_ns, late_ns, self.keep)

    def record_work(self, work_ns: int) -> None:
        append_bounded(self.work_ns, work_ns, self.keep)

    def percentile_ns(self, q: float, of: list[int] | None = None) -> int | None:
        """The q-th percentile (0-100) of the kept lateness (or ``of``), None if empty."""
        return percentile(self.lateness_ns if of is None else of, q)

    def summary(self) -> dict[str, object]:
        return {
            "work_p99_us": percentile_us(self.work_ns, 99),
            "ticks": self.ticks,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "late_p50_us": percentile_us(self.lateness_ns, 50),
            "late_p99_us": percentile_us(self.lateness_ns, 99),
            "late_max_us": round(max(self.lateness_ns) / 1000, 1) if self.lateness_ns else None,
        }


def percentile(values: list[int], q: float) -> int | None:
    """The q-th percentile (0-100) of ``values`` in whole nanoseconds
    (:func:`shared.stats.percentile`, rounded), None if empty."""
    if not values:
        return None
    return round(stats.percentile(values, q))


def percentile_us(values: list[int], q: float) -> float | None:
    """The q-th percentile (0-100) of nanosecond ``values`` in microseconds to 0.1,
    None if empty."""
    ns = percentile(values, q)
    return None if ns is None else round(ns / 1000, 1)


def append_bounded(values: list[int], value: int, keep: int) -> None:
    """Append ``value``; once ``keep`` are held, the older half goes first (bounded memory)."""
    if len(values) >= keep:
        del values[: keep // 2]
    values.append(value)


class DeadlineLoop:
    """Ticks every ``period_ns`` of mission time from ``start_ns`` until ``stop`` is set.

    ``for tick in DeadlineLoop(clock, period_ns, stop): work(tick.t_ns)``. A loop more
    than one period behind skips the deadlines it missed (counted in ``stats.skipped``)
    and goes on from the latest one, so the tick times stay on the grid.
    """

    def __init__(
        self,
        clock: MissionClock,
        period_ns: int,
        stop: threading.Event,
        *,
        start_ns: int = 0,
        end_ns: int | None = None,
        wake_after_ns: int = 0,
    ) -> None:
        """``wake_after_ns``: wake this many *wall* ns after each tick's instant (a
        consumer that lets its producers, ticking on the same grid, publish first)."""
        if period_ns <= 0:
            raise ClockError("loop period (ns)", period_ns, "must be > 0")
        if wake_after_ns < 0:
            raise ClockError("loop wake-up offset (ns)", wake_after_ns, "must be >= 0")
        self.clock = clock
        self.period_ns = int(period_ns)
        self.stop = stop
        self.start_ns = int(start_ns)
        self.end_ns = end_ns
        self.wake_after_ns = int(wake_after_ns)
        self.stats = LoopStats()

    def __iter__(self) -> Iterator[Tick]:
        clock = self.clock
        index = 0
        while not self.stop.is_set():
            t_ns = self.start_ns + index * self.period_ns
            if self.end_ns is not None and t_ns > self.end_ns:
                return
            deadline = clock.monotonic_ns_at(t_ns) + self.wake_after_ns
            now = time.monotonic_ns()
            if index > 0 and now > deadline:  # the previous tick's work overran
                self.stats.overruns += 1
            if now < deadline:
                while now < deadline:  # Event.wait may wake a little early
                    if self.stop.wait((deadline - now) / NS_PER_S):
                        return
                    now = time.monotonic_ns()
            else:
                # More than a whole period behind: jump to the latest due tick.
                behind = (clock.now_ns() - t_ns) // self.period_ns
                if behind >= 1:
                    self.stats.skipped += behind
                    index += behind
                    t_ns = self.start_ns + index * self.period_ns
                    deadline = clock.monotonic_ns_at(t_ns) + self.wake_after_ns
            late = now - deadline
            self.stats.record(late)
            yield Tick(index=index, t_ns=t_ns, late_ns=late)
            self.stats.record_work(time.monotonic_ns() - now)
            index += 1
