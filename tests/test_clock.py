"""The mission clock and its deadline loop."""

from __future__ import annotations

import argparse
import threading
import time

import pytest

from shared.clock import (
    NS_PER_S,
    ClockError,
    DeadlineLoop,
    LoopStats,
    MissionClock,
    add_clock_arguments,
    clock_from_args,
)


def test_mission_time_runs_time_scale_times_wall_time_from_the_epoch() -> None:
    epoch = time.time_ns() - 2 * NS_PER_S  # two wall seconds ago
    clock = MissionClock(epoch, time_scale=10.0)
    assert 19.5 < clock.now_s() < 21.0 + 10.0  # 20 s of mission time, plus slack for a slow CI
    assert clock.wall_s(10.0) == pytest.approx(1.0)
    mono = clock.monotonic_ns_at(clock.now_ns())
    assert abs(mono - time.monotonic_ns()) < NS_PER_S


def test_before_the_epoch_time_is_negative_and_stamps_are_clamped() -> None:
    clock = MissionClock.starting_in(60.0)
    assert clock.now_ns() < 0
    assert clock.stamp_ns() == 0


def test_two_clocks_from_the_same_epoch_agree() -> None:
    epoch = time.time_ns()
    a, b = MissionClock(epoch, 4.0), MissionClock(epoch, 4.0)
    assert abs(a.now_ns() - b.now_ns()) < NS_PER_S  # the same to well within a second


def test_to_argv_rebuilds_the_same_clock() -> None:
    clock = MissionClock(123_456_789, 2.5)
    parser = argparse.ArgumentParser()
    add_clock_arguments(parser)
    rebuilt = clock_from_args(parser.parse_args(clock.to_argv()))
    assert (rebuilt.epoch_ns, rebuilt.time_scale) == (123_456_789, 2.5)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_time_scale_is_refused(scale: float) -> None:
    with pytest.raises(ClockError, match="--time-scale"):
        MissionClock(0, scale)


def test_a_negative_epoch_is_refused() -> None:
    with pytest.raises(ClockError, match="--epoch-ns"):
        MissionClock(-1)


def test_the_loop_ticks_on_the_grid_and_stops_at_the_end() -> None:
    clock = MissionClock.starting_in(0.0, time_scale=100.0)
    loop = DeadlineLoop(clock, period_ns=100_000_000, stop=threading.Event(), end_ns=1_000_000_000)
    ticks = list(loop)
    assert [t.t_ns for t in ticks] == [t.index * 100_000_000 for t in ticks]
    assert ticks[-1].t_ns == 1_000_000_000
    assert [t.index for t in ticks] == sorted({t.index for t in ticks})
    assert loop.stats.ticks == len(ticks)
    assert len(ticks) + loop.stats.skipped == 11


def test_a_slow_tick_is_counted_and_the_missed_deadlines_are_skipped() -> None:
    clock = MissionClock.starting_in(0.0, time_scale=1.0)
    loop = DeadlineLoop(clock, period_ns=10_000_000, stop=threading.Event(), end_ns=100_000_000)
    indices = []
    for tick in loop:
        indices.append(tick.index)
        if tick.index == 0:
            time.sleep(0.05)  # five periods
    assert loop.stats.overruns >= 1
    assert loop.stats.skipped >= 3
    assert indices[0] == 0 and indices[1] >= 4
    assert max(indices) <= 10


def test_setting_stop_ends_the_loop_at_once() -> None:
    clock = MissionClock.starting_in(0.0)
    stop = threading.Event()
    loop = DeadlineLoop(clock, period_ns=3600 * NS_PER_S, stop=stop)
    timer = threading.Timer(0.05, stop.set)
    timer.start()
    ticks = list(loop)
    timer.join()
    assert [t.index for t in ticks] == [0]


def test_a_zero_period_is_refused() -> None:
    with pytest.raises(ClockError, match="period"):
        DeadlineLoop(MissionClock(0), 0, threading.Event())


def test_loop_stats_percentiles_and_bounded_memory() -> None:
    stats = LoopStats(keep=10)
    for late in range(1, 101):
        stats.record(late * 1000)
    assert stats.ticks == 100
    assert len(stats.lateness_ns) <= 10
    assert stats.percentile_ns(100) == 100_000
    summary = stats.summary()
    assert summary["ticks"] == 100 and summary["late_max_us"] == 100.0
    assert LoopStats().percentile_ns(50) is None
