from __future__ import annotations

import numpy as np
import pytest

from drone.pose_trail import PoseTrail

pytestmark = pytest.mark.pure


def path(t: np.ndarray) -> np.ndarray:
    """A circle of 4 m at 0.5 m/s, climbing 0.1 m/s."""
    w = 0.5 / 4.0
    return np.column_stack([4.0 * np.cos(w * t), 4.0 * np.sin(w * t), 5.0 + 0.1 * t])


def test_a_stamp_between_two_steps_is_placed_on_the_chord_and_the_span_is_kept() -> None:
    trail = PoseTrail(span_s=30.0, capacity=64)
    steps = np.arange(0.0, 200.0, 0.1)
    for t, xyz in zip(steps, path(steps), strict=True):
        trail.append(float(t), xyz)
    # 200 s of 10 Hz steps in a trail that started with room for 6.4 s: it grew to
    # hold 30 s and no more than twice that.
    assert 300 <= len(trail) <= 600
    stamps = np.array([199.9 - 29.95, 185.03, 199.9])
    a, b = path(np.floor(stamps * 10) / 10), path(np.ceil(stamps * 10) / 10)
    share = (stamps * 10 - np.floor(stamps * 10))[:, None]
    np.testing.assert_allclose(trail.at(stamps), a + share * (b - a), atol=1e-9)


def test_place_uses_the_step_to_now_for_fresh_stamps_and_the_trail_for_late_ones() -> None:
    trail = PoseTrail()
    steps = np.arange(0.0, 10.0, 0.1)
    for t, xyz in zip(steps, path(steps), strict=True):
        trail.append(float(t), xyz)
    now_t = 10.0
    now = path(np.array([now_t]))[0]
    stamps = np.array([9.95, 10.5, 4.0])
    where = trail.place(stamps, now, now_t)
    last = path(np.array([steps[-1]]))[0]
    np.testing.assert_allclose(where[0], last + 0.5 * (now - last), atol=1e-9)
    np.testing.assert_allclose(where[1], now)  # after the step: where the drone is
    np.testing.assert_allclose(where[2], path(np.array([4.0]))[0], atol=1e-9)


def test_a_step_at_the_newest_time_replaces_it_and_an_empty_trail_places_at_now() -> None:
    trail = PoseTrail()
    now = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(trail.place(np.array([0.5, 2.0]), now, 1.0), [now, now])
    trail.append(1.0, np.zeros(3))
    trail.append(1.0, now)
    assert len(trail) == 1
    np.testing.assert_allclose(trail.at(np.array([0.0])), [now])
