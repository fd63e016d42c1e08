"""drone.safety: whatever the commands, the integrated pose never leaves the geofence
and z never leaves [z_min, z_max] (property tests over random fences, poses, dt and
command streams, with NaN/inf/huge values), and the scenario's [geofence] section."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drone.core import DroneCore, Mode
from drone.safety import (
    CircleFence,
    Fence,
    Limits,
    PolygonFence,
    contains,
    fence_of,
    fly_checked,
    inside_point,
    limit_command,
    limits_of,
)
from drone.vehicle import Pose, Unicycle, VehicleCommand
from shared.errors import ScenarioError
from shared.scenario import load_scenario
from tests.mission_harness import SMALL_SCENARIO

pytestmark = pytest.mark.pure

PROPERTY = settings(max_examples=150, deadline=None, derandomize=True, database=None)

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-5.0, 5.0)
COMMANDS = st.lists(
    st.builds(VehicleCommand, ANY_FLOAT, ANY_FLOAT, ANY_FLOAT)
    | st.builds(VehicleCommand, st.floats(-3, 3), st.floats(0, 10), st.just(0.0)),
    max_size=60,
)
LIMITS = st.builds(
    lambda v, u, w, z0, dz: Limits(v, u, w, z0, z0 + dz),
    st.floats(0.1, 5.0),
    st.floats(0.1, 3.0),
    st.floats(0.1, 3.0),
    st.floats(0.0, 10.0),
    st.floats(0.0, 30.0),
)


@st.composite
def fences(draw: st.DrawFn) -> Fence:
    cx, cy = draw(st.floats(-100, 100)), draw(st.floats(-100, 100))
    if draw(st.booleans()):
        return CircleFence(cx, cy, draw(st.floats(0.5, 50.0)))
    # A star-shaped simple polygon (convex or not): vertices at sorted angles.
    n = draw(st.integers(3, 9))
    angles = sorted(draw(st.lists(st.floats(0, 2 * math.pi), min_size=n, max_size=n, unique=True)))
    radii = draw(st.lists(st.floats(1.0, 40.0), min_size=n, max_size=n))
    vertices = tuple(
        (cx + r * math.cos(a), cy + r * math.sin(a)) for a, r in zip(angles, radii, strict=True)
    )
    return PolygonFence(vertices)


@st.composite
def start_inside(draw: st.DrawFn, fence: Fence) -> tuple[float, float]:
    ix, iy = inside_point(fence)
    t = draw(st.floats(0.0, 0.999))
    # On the way from the inside point to a random far point, the last point inside.
    angle = draw(st.floats(0, 2 * math.pi))
    far = 200.0
    lo, hi = 0.0, far
    for _ in range(40):
        mid = (lo + hi) / 2
        if contains(fence, ix + mid * math.cos(angle), iy + mid * math.sin(angle)):
            lo = mid
        else:
            hi = mid
    d = t * lo
    x, y = ix + d * math.cos(angle), iy + d * math.sin(angle)
    # A non-convex fence can be left and re-entered along the ray: then start inside.
    return (x, y) if contains(fence, x, y) else (ix, iy)


@PROPERTY
@given(st.data(), fences(), LIMITS, COMMANDS, st.floats(0.01, 1.0), st.floats(0, 2 * math.pi))
def test_the_integrated_pose_never_leaves_the_fence_nor_the_altitude_limits(
    data: st.DataObject,
    fence: Fence,
    limits: Limits,
    commands: list[VehicleCommand],
    dt: float,
    heading: float,
) -> None:
    if not contains(fence, *inside_point(fence)):
        return  # a degenerate polygon drawn by chance (collinear vertices)
    x, y = data.draw(start_inside(fence))
    z = data.draw(st.floats(limits.z_min, limits.z_max))
    vehicle = Unicycle(
        Pose(x, y, z, heading), limits.v_max, limits.u_max, limits.w_max, limits.z_min, limits.z_max
    )
    for command in commands * 3:
        safe = limit_command(command, vehicle.pose, dt, limits, fence)
        assert all(math.isfinite(c) for c in (safe.u, safe.v, safe.w))
        pose = vehicle.apply(safe, dt)
        assert contains(fence, pose.x, pose.y), f"left the fence at {pose} after {safe}"
        assert limits.z_min <= pose.z <= limits.z_max


STALLS = st.lists(st.floats(0.0, 0.3) | st.floats(0.3, 60.0), min_size=1, max_size=30)
"""Wall gaps between two ticks, in periods: on time, late, or stalled (up to 60 periods)."""


@PROPERTY
@given(st.data(), fences(), LIMITS, COMMANDS, st.floats(0.01, 1.0), STALLS)
def test_random_stalls_never_take_the_vehicle_out_of_the_fence(
    data: st.DataObject,
    fence: Fence,
    limits: Limits,
    commands: list[VehicleCommand],
    period: float,
    stalls: list[float],
) -> None:
    """As the node's loop: each command is checked over two periods, then flown for the
    gap to the next tick, which is one period plus a random stall."""
    if not contains(fence, *inside_point(fence)):
        return  # a degenerate polygon drawn by chance (collinear vertices)
    x, y = data.draw(start_inside(fence))
    z = data.draw(st.floats(limits.z_min, limits.z_max))
    vehicle = Unicycle(
        Pose(x, y, z, 0.0), limits.v_max, limits.u_max, limits.w_max, limits.z_min, limits.z_max
    )
    horizon = 2 * period
    for i, command in enumerate(commands * 2):
        safe = limit_command(command, vehicle.pose, horizon, limits, fence)
        gap = period * (1.0 + stalls[i % len(stalls)])
        held = fly_checked(vehicle, safe, gap, horizon)
        assert held == max(0.0, gap - horizon)
        pose = vehicle.pose
        assert contains(fence, pose.x, pose.y), f"left the fence at {pose} after {safe}"
        assert limits.z_min <= pose.z <= limits.z_max


def test_a_3_s_stall_flies_no_further_than_the_checked_horizon() -> None:
    """The fault seen in the field: 3 s of SIGSTOP at 0.1 s periods and 0.5 m/s would
    fly the last command for 30 periods, 15 m; it is flown for two periods only."""
    fence = CircleFence(0.0, 0.0, 5.0)
    limits = Limits(0.5, 1.0, 1.0, 0.0, 10.0)
    vehicle = Unicycle(Pose(3.0, 0.0, 5.0, 0.0), 0.5, 1.0, 1.0, 0.0, 10.0)
    safe = limit_command(VehicleCommand(0.0, 0.5, 0.0), vehicle.pose, 0.2, limits, fence)
    assert safe.v == 0.5  # 0.1 m over the horizon: safe as asked
    assert fly_checked(vehicle, safe, 3.0, 0.2) == pytest.approx(2.8)
    assert vehicle.pose.x == pytest.approx(3.1)
    assert contains(fence, *vehicle.pose.xy())


@PROPERTY
@given(LIMITS, st.floats(-50, 80), ANY_FLOAT, st.floats(0.01, 2.0))
def test_altitude_is_held_within_limits_by_the_limiter_alone(
    limits: Limits, z: float, w: float, dt: float
) -> None:
    safe = limit_command(VehicleCommand(0.0, 0.0, w), Pose(0, 0, z, 0), dt, limits, None)
    assert abs(safe.w) <= limits.w_max
    if limits.z_min <= z <= limits.z_max:
        assert limits.z_min - 1e-9 <= z + safe.w * dt <= limits.z_max + 1e-9
    elif z > limits.z_max:
        assert safe.w < 0.0
    else:
        assert safe.w > 0.0


def test_a_safe_command_is_flown_unchanged_and_a_wall_stops_forward_motion() -> None:
    fence = CircleFence(0.0, 0.0, 10.0)
    limits = Limits(1.0, 1.0, 1.0, 2.0, 30.0)
    go = VehicleCommand(0.1, 0.8, 0.0)
    assert limit_command(go, Pose(0, 0, 5, 0), 0.1, limits, fence) == go
    at_wall = Pose(9.9999, 0.0, 5.0, 0.0)  # heading +x, straight out
    safe = limit_command(VehicleCommand(0.0, 1.0, 0.0), at_wall, 0.1, limits, fence)
    assert safe.v == 0.0 and abs(safe.u) == limits.u_max


def test_a_drone_outside_the_fence_turns_and_comes_back() -> None:
    fence = CircleFence(0.0, 0.0, 5.0)
    limits = Limits(1.0, 1.0, 1.0, 2.0, 30.0)
    vehicle = Unicycle(Pose(8.0, 0.0, 5.0, 0.0), 1.0, 1.0, 1.0, 2.0, 30.0)
    for _ in range(300):
        vehicle.apply(limit_command(VehicleCommand(0, 1, 0), vehicle.pose, 0.1, limits, fence), 0.1)
    assert contains(fence, vehicle.pose.x, vehicle.pose.y)


def _scenario(tmp_path: Path, extra: str) -> Path:
    text = SMALL_SCENARIO.format(name="g", count=3, seed=1, duration=10.0) + extra
    path = tmp_path / "s.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_scenario_geofence_circle_polygon_and_stale_limit(tmp_path: Path) -> None:
    s = load_scenario(_scenario(tmp_path, "[geofence]\ncircle = [0.0, 0.0, 20.0]\n"))
    assert fence_of(s.geofence) == CircleFence(0.0, 0.0, 20.0)
    assert s.safety.stale_limit_s == 1.0
    poly = (
        "[geofence]\npolygon = [[-1, -1], [9, -1], [9, 9], [-1, 9]]\n[safety]\nstale_limit_s = 2\n"
    )
    s = load_scenario(_scenario(tmp_path, poly))
    assert fence_of(s.geofence) == PolygonFence(((-1, -1), (9, -1), (9, 9), (-1, 9)))
    assert s.safety.stale_limit_s == 2.0
    assert load_scenario(_scenario(tmp_path, "")).geofence is None
    assert limits_of(s.drone).z_max == s.drone.z_max_m


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        ("[geofence]\n", "exactly one of circle or polygon"),
        ("[geofence]\ncircle = [0, 0]\n", "[geofence] circle"),
        ("[geofence]\ncircle = [0, 0, -1]\n", "radius must be > 0"),
        ("[geofence]\npolygon = [[0, 0], [1, 1]]\n", ">= 3"),
        ("[geofence]\npolygon = [[0, 0], [1, 1], [2, 2]]\n", "enclose an area"),
        ("[geofence]\ncircle = [50, 50, 1]\n", "inside the [geofence]"),
        ("[geofence]\nbox = 1\n", "unknown key"),
        ("[safety]\nstale_limit_s = 0\n", "stale_limit_s"),
    ],
)
def test_bad_geofence_is_a_clear_error(tmp_path: Path, extra: str, fragment: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(_scenario(tmp_path, extra))
    assert fragment in str(info.value)


@PROPERTY
@given(
    st.lists(st.sampled_from(["start", "hold", "resume", "land", "abort", "fly", ""]), max_size=12)
)
def test_land_and_abort_are_always_obeyed(tmp_path_factory: object, names: list[str]) -> None:
    s = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "fig5.toml")
    core = DroneCore(s)
    for name in names:
        core.command(name)
    ok, mode, _ = core.command("abort")
    assert ok and mode == Mode.ABORTED
    core = DroneCore(s)
    for name in names:
        core.command(name)
    before = core.mode
    ok, mode, _ = core.command("land")
    if before in (Mode.LANDED, Mode.ABORTED):
        assert not ok
    else:
        assert ok and mode == Mode.LANDING


def test_a_flight_cut_short_between_the_checked_points_stays_in_the_fence() -> None:
    """A tight turn checked over two long periods and flown for one: the pose it stops at
    lies between two of the points checked, on an arc that bulges past them (found by
    the stall property: 1.3 mm outside a circle of r 3.18)."""
    fence = CircleFence(0.0, 0.0, 3.181640625)
    limits = Limits(1.990234375, 1.568359375, 1.0, 0.0, 0.0)
    vehicle = Unicycle(Pose(1.1700498795765175, 0.0, 0.0, 0.0), *dataclasses.astuple(limits))
    period = 0.890625
    for command in [
        VehicleCommand(2.0, 2.0, 0.0),
        VehicleCommand(-0.921875, 0.0, 0.0),
        VehicleCommand(0.0234375, 1.0, 0.0),
    ] * 2:
        safe = limit_command(command, vehicle.pose, 2 * period, limits, fence)
        fly_checked(vehicle, safe, period * 1.04, 2 * period)
        assert contains(fence, *vehicle.pose.xy()), vehicle.pose
