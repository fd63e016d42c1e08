"""The mission frame ↔ the autopilot's NED frame, and the setpoint of a unicycle command."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drone.frames import (
    Geodetic,
    MissionFrame,
    Setpoint,
    geodetic_of_ned,
    ned_of_geodetic,
    setpoint_of_command,
    yaw_of_heading,
)
from drone.vehicle import Pose, Unicycle, VehicleCommand

pytestmark = pytest.mark.pure

FRAME = MissionFrame(2.0, -1.0)
HOME = Geodetic(35.0, 149.0, 584.0)
LIMITS = (1.0, 1.0)  # ū, w̄


def test_north_is_mission_y_and_east_is_mission_x() -> None:
    pose = FRAME.pose_of_ned(3.0, 4.0, -5.0, 0.0)  # 3 m north, 4 m east, 5 m up, facing north
    assert (pose.x, pose.y, pose.z) == (6.0, 2.0, 5.0)
    assert pose.heading == pytest.approx(math.pi / 2)
    assert FRAME.pose_of_ned(0, 0, 0, math.pi / 2).heading == pytest.approx(0.0)  # east
    assert FRAME.pose_of_ned(0, 0, 0, math.pi).heading == pytest.approx(3 * math.pi / 2)


@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(0.0, 2 * math.pi - 1e-9))
def test_the_mapping_goes_back_and_forth(x: float, y: float, heading: float) -> None:
    north, east = FRAME.ned_of_xy(x, y)
    pose = FRAME.pose_of_ned(north, east, -1.0, yaw_of_heading(heading))
    assert pose.x == pytest.approx(x, abs=1e-9) and pose.y == pytest.approx(y, abs=1e-9)
    assert math.remainder(pose.heading - heading, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-100, 100))
def test_geodetic_round_trip_within_a_millimetre(north: float, east: float, down: float) -> None:
    point = geodetic_of_ned(HOME, north, east, down)
    back = ned_of_geodetic(HOME, point)
    assert back == pytest.approx((north, east, down), abs=1e-3)


def test_one_degree_of_latitude_is_about_111_km() -> None:
    north, east, _ = ned_of_geodetic(HOME, Geodetic(36.0, 149.0, 584.0))
    assert north == pytest.approx(110_950, rel=2e-3) and east == pytest.approx(0.0)


def _setpoint(
    cmd: VehicleCommand, pose: Pose, hold: tuple[float, float] | None = None, z: float = 5.0
) -> tuple[Setpoint, Pose]:
    then = Unicycle(pose, 0.5, 1.0, 1.0, 2.0, 30.0).predict(cmd, 0.1)
    return setpoint_of_command(FRAME, pose, cmd, then, hold, z, LIMITS), then


def test_cruising_goes_one_period_ahead_with_its_speed_fed_forward() -> None:
    pose = Pose(2.0, -1.0, 5.0, math.pi / 2)  # at the origin of NED, facing north
    sp, _ = _setpoint(VehicleCommand(0.0, 0.5, 0.0), pose)
    assert (sp.north, sp.east) == pytest.approx((0.05, 0.0))
    assert (sp.v_north, sp.v_east, sp.v_down) == pytest.approx((0.5, 0.0, 0.0))
    assert sp.yaw == pytest.approx(0.0) and sp.yaw_rate == 0.0


def test_a_turn_below_the_limit_is_a_yaw_goal_without_rate_and_at_it_a_rate() -> None:
    pose = Pose(2.0, -1.0, 5.0, math.pi / 2)
    small, _ = _setpoint(VehicleCommand(0.3, 0.0, 0.0), pose, hold=(2.0, -1.0))
    assert small.yaw == pytest.approx(-0.03) and small.yaw_rate == 0.0  # left = anticlockwise
    assert (small.north, small.east, small.v_north) == (0.0, 0.0, 0.0)  # turns on the spot
    full, _ = _setpoint(VehicleCommand(-1.0, 0.0, 0.0), pose, hold=(2.0, -1.0))
    assert full.yaw == pytest.approx(0.1) and full.yaw_rate == pytest.approx(1.0)


def test_a_climb_sized_to_arrive_has_no_feed_forward_at_full_rate_it_has() -> None:
    pose = Pose(0.0, 0.0, 5.0, 0.0)
    arrive, _ = _setpoint(VehicleCommand(0.0, 0.0, 0.4), pose, z=5.04)
    assert arrive.down == pytest.approx(-5.04) and arrive.v_down == 0.0
    climb, _ = _setpoint(VehicleCommand(0.0, 0.0, 1.0), pose, z=5.1)
    assert climb.v_down == pytest.approx(-1.0)
