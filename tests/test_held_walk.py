"""The walk the motion detector weighs rest against while a group walks: the tracker's
velocity at each window's start with the information it had on it
(drone.past_walks, drone.motion_windows), and no one beacon calling the group standing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.motion_state import MotionDetector, MotionStateConfig
from drone.motion_windows import WindowTester
from drone.past_walks import PastWalks
from tests.motion_readings import MODEL, TARGETS, drive

pytestmark = pytest.mark.pure

SLOTS = np.arange(len(TARGETS))


def test_a_group_followed_into_a_stop_by_a_fit_that_slows_with_it_is_found_standing() -> None:
    # A constant-velocity fit over a walk and the stop after it holds the group slower and
    # slower (stop_and_go at 2 dB: the mean held speed 0.10 -> 0.05 m/s over 30 s of the
    # stop); rest is weighed against the walk held at each window's start, so the stop is
    # found as soon as with a fit that still holds the whole walk.
    walk = np.tile([0.15, 0.05], (4, 1))
    found = []
    for fade_s in (20.0, math.inf):
        detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
        _, where = drive(detector, walk, 30.0, 2.0, 1)
        assert detector.moving

        def held(t: float, fade_s: float = fade_s) -> np.ndarray:
            return walk * max(0.0, 1.0 - (t - 30.0) / fade_s)

        still = np.zeros_like(walk)
        stopped, _ = drive(detector, still, 30.0, 2.0, 2, t0=30.0, start=where, held=held)
        assert len(stopped) == 1 and not detector.moving
        found.append(stopped[0])
    assert found[0] == found[1] and found[0] - 30.0 <= 20.0


def test_one_beacon_held_at_a_walk_it_never_had_does_not_call_the_group_standing() -> None:
    # Fig. 7 at 2 dB, noise seed 6: a target standing in truth, held at 0.34 m/s 24 s
    # before, gave 23 nats for rest alone while the others, held walking, told little.
    # Here three targets walk at 4 cm/s, held so, and one stands, held at 0.34 m/s.
    walk = np.tile([0.04, 0.0], (4, 1))
    walk[2] = 0.0
    told = walk.copy()
    told[2] = [0.34, -0.05]
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
    changes, _ = drive(detector, walk, 40.0, 2.0, 3, held=told)
    assert changes == [] and detector.moving
    # A lone walker is its own evidence: the same target held at 0.34 m/s, the others
    # held standing, calls the group standing.
    told = np.zeros((4, 2))
    told[2] = [0.34, -0.05]
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
    changes, _ = drive(detector, np.zeros((4, 2)), 40.0, 2.0, 3, held=told)
    assert changes and not detector.moving


def window_rest_nats(info: np.ndarray | None, seed: int) -> np.ndarray:
    """Rest over a held walk of 0.2 m/s for four standing targets, one 16 s window."""
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
    held = np.tile([0.2, 0.0], (4, 1))
    drive(detector, np.zeros((4, 2)), 16.0, 2.0, seed)
    start = np.column_stack([TARGETS, np.zeros((4, 3))])
    tester = WindowTester(MODEL, MotionStateConfig())
    test = tester.test(15.9, 16.0, detector._ring(SLOTS), SLOTS, start, held, 4.0,
                       held_info=info)  # fmt: skip
    assert test is not None and test.valid.all()
    return test.rest_nats


def test_a_held_velocity_weighs_as_much_as_the_tracker_knew_it() -> None:
    def total(info: np.ndarray | None) -> float:
        return float(sum(window_rest_nats(info, seed).sum() for seed in range(4, 12)))

    exact = total(None)
    sure = total(np.tile(np.eye(2) / 0.01**2, (4, 1, 1)))  # known to 1 cm/s
    vague = total(np.tile(np.eye(2) / 0.5**2, (4, 1, 1)))  # to 0.5 m/s
    unknown = total(np.zeros((4, 2, 2)))  # the walk fitted freely
    assert exact > 16.0  # 32 beacon-windows
    assert sure == pytest.approx(exact, rel=0.05)
    assert vague < 0.25 * exact
    assert unknown < 0.1 * exact


def test_past_walks_give_the_round_at_a_windows_start() -> None:
    past = PastWalks(4, 5)
    for k in range(7):  # a ring of 5: rounds 2-6 kept
        cov = np.tile(np.eye(2) * (k + 1.0), (2, 1, 1))
        past.keep(float(k), np.array([0, 2]), np.full((2, 2), float(k)), cov)
    v, info = past.at(4.5, np.array([0, 1, 2]))
    assert v[:, 0].tolist() == [4.0, 0.0, 4.0]  # slot 1 was not kept: zero…
    assert np.allclose(info[0], np.eye(2) / 5.0) and not info[1].any()  # …and no information
    v, _ = past.at(0.0, np.array([0]))  # older than any kept: the oldest kept
    assert v[0, 0] == 2.0
    past.forget()
    past.keep(10.0, np.array([0]), np.ones((1, 2)), None)
    v, info = past.at(3.0, np.array([0]))
    assert v[0, 0] == 1.0 and not info.any()
    grown = past.grown(8)
    assert grown.at(10.0, np.array([0, 7]))[0].tolist() == [[1.0, 1.0], [0.0, 0.0]]
