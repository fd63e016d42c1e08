"""Beacon motion models: static and constant velocity (the group drift of Fig. 7)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beacon.motion import ConstantVelocity, MotionError, Static, motion_for
from shared.errors import RangecoverError
from shared.scenario import BeaconSpec, load_scenario

pytestmark = pytest.mark.pure

ROOT = Path(__file__).resolve().parent.parent
values = st.floats(-1e3, 1e3)
times = st.floats(0.0, 1e4)


def test_static_never_moves() -> None:
    m = Static((3.0, -1.0))
    assert m.position(0.0) == m.position(1e6) == (3.0, -1.0)


def test_constant_velocity() -> None:
    m = ConstantVelocity((1.0, 2.0), (0.2, -0.1))
    assert m.position(0.0) == (1.0, 2.0)
    assert m.position(10.0) == pytest.approx((3.0, 1.0))
    assert m.speed_mps == pytest.approx(math.hypot(0.2, 0.1))
    later = ConstantVelocity((1.0, 2.0), (0.2, -0.1), t0_s=5.0)
    assert later.position(15.0) == pytest.approx((3.0, 1.0))


@settings(max_examples=200, deadline=None)
@given(values, values, st.floats(-1, 1), st.floats(-1, 1), times, times)
def test_constant_velocity_is_a_straight_line_at_constant_speed(
    x: float, y: float, vx: float, vy: float, t1: float, t2: float
) -> None:
    m = ConstantVelocity((x, y), (vx, vy))
    a, b = m.position(t1), m.position(t2)
    mid = m.position((t1 + t2) / 2)
    assert mid == pytest.approx(((a[0] + b[0]) / 2, (a[1] + b[1]) / 2), abs=1e-6)
    assert math.dist(a, b) == pytest.approx(m.speed_mps * abs(t2 - t1), rel=1e-9, abs=1e-6)


def test_motion_for_picks_the_model() -> None:
    still = motion_for(BeaconSpec("b1", (1.0, 1.0)))
    assert isinstance(still, Static)
    moving = motion_for(BeaconSpec("b2", (1.0, 1.0), (0.1, 0.0)))
    assert isinstance(moving, ConstantVelocity)
    assert moving.position(10.0) == pytest.approx((2.0, 1.0))


def test_fig7_group_drifts_in_one_direction() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "fig7.toml")
    motions = [motion_for(b) for b in scenario.beacons]
    assert len(motions) == 10
    for spec, m in zip(scenario.beacons, motions, strict=True):
        start, end = m.position(0.0), m.position(120.0)
        assert start == spec.position
        # Toward +X only, at a speed in [0, 0.2] m/s.
        assert end[1] == pytest.approx(start[1])
        assert 0.0 <= end[0] - start[0] <= 0.2 * 120.0 + 1e-9
    speeds = {round(math.hypot(*b.velocity), 12) for b in scenario.beacons}
    assert len(speeds) > 1  # one speed per target, not one for the group


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_non_finite_time_raises(t: float) -> None:
    for m in (Static((0.0, 0.0)), ConstantVelocity((0.0, 0.0), (1.0, 0.0))):
        with pytest.raises(MotionError, match="t_s") as info:
            m.position(t)
        assert isinstance(info.value, RangecoverError)


def test_bad_construction_raises() -> None:
    with pytest.raises(MotionError, match="velocity"):
        ConstantVelocity((0.0, 0.0), (math.nan, 0.0))
    with pytest.raises(MotionError, match="at"):
        Static((math.inf, 0.0))
    with pytest.raises(MotionError, match="t0_s"):
        ConstantVelocity((0.0, 0.0), (0.0, 0.0), t0_s=math.nan)


def test_piecewise_walks_stops_and_walks_on_then_stays() -> None:
    from beacon.motion import Piecewise

    walk = Piecewise((1.0, 2.0), (((0.5, 0.0), 10.0), ((0.0, 0.0), 5.0), ((0.0, -1.0), 2.0)))
    assert walk.position(0.0) == (1.0, 2.0)
    assert walk.position(4.0) == pytest.approx((3.0, 2.0))
    assert walk.position(10.0) == pytest.approx((6.0, 2.0))
    assert walk.position(14.0) == pytest.approx((6.0, 2.0))  # stopped
    assert walk.position(16.0) == pytest.approx((6.0, 1.0))
    assert walk.position(100.0) == pytest.approx((6.0, 0.0))  # stays after the last
    with pytest.raises(MotionError):
        Piecewise((0.0, 0.0), (((1.0, 0.0), 0.0),))


def test_scenario_segments_and_schedules_move_the_targets() -> None:
    from shared.scenario import parse_scenario

    segments = [
        {"velocity": [1.0, 0.0], "duration_s": 2.0},
        {"velocity": [0.0, 0.0], "duration_s": 5.0},
    ]
    walker = {"id": "w", "position": [0.0, 0.0], "segments": segments}
    sc = parse_scenario({"beacon": [walker, {"id": "s", "position": [3.0, 3.0]}]})
    assert motion_for(sc.beacons[0]).position(9.0) == pytest.approx((2.0, 0.0))
    group = parse_scenario(
        {"targets": {"count": 4, "speed_range": [0.1, 0.2], "schedule": [[1.0, 10.0], [0.0, 10.0]]}}
    )
    for spec in group.beacons:
        m = motion_for(spec)
        assert m.position(10.0) != spec.position
        assert m.position(10.0) == m.position(20.0) == m.position(60.0)
