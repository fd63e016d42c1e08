"""When the recorder opens its session anew (groundstation/recording/supervisor.py)."""

from __future__ import annotations

import pytest

from groundstation.recording.supervisor import SilenceWatch

pytestmark = pytest.mark.pure


def test_a_session_that_never_heard_anyone_is_never_reopened() -> None:
    watch = SilenceWatch(2.0, now_s=0.0)
    assert not any(watch.silent(t / 10, heard=False) for t in range(1000))


def test_silence_after_someone_was_heard_reopens_after_the_delay() -> None:
    watch = SilenceWatch(2.0, now_s=0.0)
    assert not watch.silent(1.0, heard=True)
    assert not watch.silent(2.9, heard=False)
    assert watch.silent(3.0, heard=False)
    # The new session gets the whole delay to hear someone, and again after that.
    watch.reopened(3.5)
    assert not watch.silent(5.4, heard=False)
    assert watch.silent(5.5, heard=False)
    watch.reopened(5.5)
    assert not watch.silent(6.0, heard=True)
    assert not watch.silent(7.9, heard=False)
    assert watch.silent(8.0, heard=False)


def test_a_linked_session_that_is_not_fed_reopens_after_the_delay() -> None:
    # Linked to its router, but no sample while a drone is alive: as silent as no router.
    watch = SilenceWatch(2.0, now_s=0.0)
    assert not watch.silent(1.0, heard=True, fed=True)
    assert not watch.silent(2.9, heard=True, fed=False)
    assert watch.silent(3.0, heard=True, fed=False)
    watch.reopened(3.0)
    assert not watch.silent(4.0, heard=True, fed=False)
    assert not watch.silent(4.5, heard=True, fed=True)  # fed again: the delay starts anew
    assert not watch.silent(6.4, heard=False, fed=False)
    assert watch.silent(6.5, heard=False, fed=False)


def test_a_session_never_linked_is_not_reopened_for_want_of_samples() -> None:
    watch = SilenceWatch(2.0, now_s=0.0)
    assert not any(watch.silent(t / 10, heard=False, fed=False) for t in range(1000))


@pytest.mark.parametrize("after_s", [0.0, -1.0, float("nan")])
def test_the_delay_must_be_positive(after_s: float) -> None:
    with pytest.raises(ValueError, match="> 0"):
        SilenceWatch(after_s, now_s=0.0)
