"""Whether the states on a drone's key can all be that drone's
(groundstation.recording.span.OneWriter): one drone process publishes one state per
control tick, seq counting from 0, stamps on the tick grid."""

from __future__ import annotations

import random

import pytest

from groundstation.recording.span import OneWriter, second_writer

pytestmark = pytest.mark.pure

PERIOD_NS = 100_000_000


def drone(ticks: list[int], tag: bytes) -> list[tuple[int, int, bytes]]:
    """The states of one drone process at these control ticks, seq counting from 0."""
    return [(t * PERIOD_NS, seq, tag + bytes(str(seq), "ascii")) for seq, t in enumerate(ticks)]


def test_one_drone_in_any_order_with_losses_late_ticks_and_a_restart_is_one_writer() -> None:
    rng = random.Random(3)
    ticks = [0]
    for _ in range(300):
        ticks.append(ticks[-1] + rng.choice((1, 1, 1, 2, 3)))  # a late tick skips grid points
    states = [s for s in drone(ticks, b"d") if s[1] % 7]  # lost
    states += drone(list(range(ticks[-1] + 20, ticks[-1] + 60)), b"r")  # started anew
    states += states[:10]  # heard twice
    rng.shuffle(states)
    assert second_writer(states, PERIOD_NS) is None


@pytest.mark.parametrize(
    "forged",
    [
        (10 * PERIOD_NS, 10**6),  # a drone's stamp
        (10 * PERIOD_NS, 10),  # a drone's stamp and seq
        (10 * PERIOD_NS + 5, 11),  # the next seq, between two ticks
        (10 * PERIOD_NS + 5, 0),  # as if a drone process started anew
        (70 * PERIOD_NS, 50),  # ahead of the drone's seq
    ],
)
@pytest.mark.parametrize("order", [1, 2, 3])
def test_a_state_put_among_the_drones_is_found(forged: tuple[int, int], order: int) -> None:
    states = [*drone(list(range(100)), b"d"), (*forged, b"forged")]
    random.Random(order).shuffle(states)
    problem = second_writer(states, PERIOD_NS)
    assert problem is not None and f"seq {forged[1]}" in problem, problem


def test_a_state_stamped_ahead_of_the_clock_is_no_drones() -> None:
    check = OneWriter(PERIOD_NS)
    assert check.add(10 * PERIOD_NS, 10, b"s", now_ns=10 * PERIOD_NS + 1) is None
    assert check.add(11 * PERIOD_NS, 11, b"s", now_ns=10 * PERIOD_NS) is None  # a tick ahead
    problem = check.add(13 * PERIOD_NS, 13, b"s", now_ns=11 * PERIOD_NS)
    assert problem == "a state stamped 1.300 s came at 1.100 s"
    assert check.add(14 * PERIOD_NS, 14, b"s") == problem  # the first problem stays
