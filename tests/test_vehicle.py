"""The unicycle of eq. (1): exact integration, limits, and separate vertical motion."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drone.vehicle import Pose, Unicycle, VehicleCommand, wrap_angle

pytestmark = pytest.mark.pure

LIMITS = {"v_max": 0.5, "u_max": 1.0, "w_max": 1.0, "z_min": 2.0, "z_max": 30.0}


def vehicle(x: float = 0.0, y: float = 0.0, z: float = 5.0, heading: float = 0.0) -> Unicycle:
    return Unicycle(Pose(x, y, z, heading), **LIMITS)


def test_straight_line_when_not_turning() -> None:
    v = vehicle(heading=math.pi / 2)
    pose = v.apply(VehicleCommand(0.0, 0.5, 0.0), 2.0)
    assert pose.x == pytest.approx(0.0, abs=1e-12)
    assert pose.y == pytest.approx(1.0)
    assert pose.heading == pytest.approx(math.pi / 2)


def test_full_circle_returns_to_start() -> None:
    v = vehicle(x=1.0, y=2.0, heading=0.3)
    pose = v.apply(VehicleCommand(1.0, 0.5, 0.0), 2.0 * math.pi)
    assert (pose.x, pose.y) == pytest.approx((1.0, 2.0), abs=1e-9)
    assert math.cos(pose.heading) == pytest.approx(math.cos(0.3))


def test_quarter_arc_matches_geometry() -> None:
    # Heading +x, turning left at 1 rad/s with 0.5 m/s: a circle of radius 0.5 m
    # centred at (0, 0.5); a quarter turn ends at (0.5, 0.5) heading +y.
    pose = vehicle().apply(VehicleCommand(1.0, 0.5, 0.0), math.pi / 2)
    assert (pose.x, pose.y) == pytest.approx((0.5, 0.5), abs=1e-12)
    assert pose.heading == pytest.approx(math.pi / 2)


def test_one_long_step_equals_many_short_ones() -> None:
    cmd = VehicleCommand(-0.7, 0.4, 0.0)
    a, b = vehicle(heading=1.0), vehicle(heading=1.0)
    a.apply(cmd, 1.0)
    for _ in range(100):
        b.apply(cmd, 0.01)
    assert (a.pose.x, a.pose.y) == pytest.approx((b.pose.x, b.pose.y), abs=1e-9)


def test_limits_are_clamped() -> None:
    v = vehicle()
    flown = v.limit(VehicleCommand(5.0, 3.0, 0.0))
    assert flown == VehicleCommand(1.0, 0.5, 0.0)
    assert v.limit(VehicleCommand(-5.0, -1.0, 0.0)) == VehicleCommand(-1.0, 0.0, 0.0)
    assert v.limit(VehicleCommand(0.0, 0.0, -9.0)) == VehicleCommand(0.0, 0.0, -1.0)


def test_climbing_and_flying_at_once_is_the_arc_plus_the_climb() -> None:
    both = vehicle(x=3.0, y=4.0, heading=1.0).apply(VehicleCommand(1.0, 0.5, 0.5), 2.0)
    flat = vehicle(x=3.0, y=4.0, heading=1.0).apply(VehicleCommand(1.0, 0.5, 0.0), 2.0)
    assert (both.x, both.y, both.heading) == (flat.x, flat.y, flat.heading)
    assert (flat.x, flat.y) != (3.0, 4.0)
    assert both.z == pytest.approx(flat.z + 1.0)


def test_altitude_is_clamped() -> None:
    v = vehicle(z=3.0)
    assert v.apply(VehicleCommand(0.0, 0.0, -1.0), 5.0).z == 2.0
    assert v.apply(VehicleCommand(0.0, 0.0, 1.0), 100.0).z == 30.0


def test_non_finite_command_means_stop() -> None:
    v = vehicle(x=1.0)
    pose = v.apply(VehicleCommand(math.nan, math.inf, math.nan), 1.0)
    assert (pose.x, pose.y, pose.z) == (1.0, 0.0, 5.0)


def test_bad_limits_raise() -> None:
    with pytest.raises(ValueError, match="z_min"):
        Unicycle(Pose(0, 0, 5, 0), 0.5, 1.0, 1.0, z_min=10.0, z_max=5.0)


def test_wrap_angle() -> None:
    assert wrap_angle(-math.pi / 2) == pytest.approx(3 * math.pi / 2)
    assert wrap_angle(5 * math.pi) == pytest.approx(math.pi)
    assert 0.0 <= wrap_angle(-1e-18) < 2 * math.pi


@settings(max_examples=200, deadline=None)
@given(
    u=st.floats(-5, 5),
    v=st.floats(-5, 5),
    w=st.floats(-5, 5),
    dt=st.floats(0.001, 2.0),
    heading=st.floats(-10, 10),
    z=st.floats(2.0, 30.0),
)
def test_invariants(u: float, v: float, w: float, dt: float, heading: float, z: float) -> None:
    car = vehicle(z=z, heading=heading)
    before = car.pose
    flown = car.limit(VehicleCommand(u, v, w))
    after = car.apply(VehicleCommand(u, v, w), dt)
    assert abs(flown.u) <= 1.0 and 0.0 <= flown.v <= 0.5 and abs(flown.w) <= 1.0
    assert 2.0 <= after.z <= 30.0
    assert 0.0 <= after.heading < 2 * math.pi
    moved = math.hypot(after.x - before.x, after.y - before.y)
    assert moved <= flown.v * dt + 1e-9  # a chord is never longer than the arc
    assert abs(after.z - before.z) <= abs(flown.w) * dt + 1e-9
    if flown.w == 0.0:
        assert after.z == before.z
