"""The one place where the autopilot's frames meet the mission frame (pure).

Mission frame: x east, y north, z up (m), heading counter-clockwise from +x (rad), as
the unicycle of eq. (1) uses it. The autopilot's local frame is NED with its origin at
home: x north, y east, z down; yaw clockwise from north. The mission-frame point of the
NED origin is ``origin`` (``[vehicle] origin``, default ``[drone] start``)::

    x = origin_x + east       y = origin_y + north       z = -down
    heading = π/2 - yaw        (and back: yaw = π/2 - heading)

Geodetic points (fence vertices, SIMSTATE's true position) go through the local tangent
plane at home on the WGS-84 ellipsoid: errors below 1 mm within 1 km of home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drone.vehicle import Pose, VehicleCommand, wrap_angle

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3
_AT_LIMIT = 0.999


@dataclass(frozen=True)
class Geodetic:
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True)
class Setpoint:
    """A NED position (m) with its velocity feed-forward (m/s), and a yaw (rad)."""

    north: float
    east: float
    down: float
    v_north: float
    v_east: float
    v_down: float
    yaw: float
    yaw_rate: float
    """Clockwise (rad/s): the autopilot turns its yaw target on at this rate."""


def _radii(lat_deg: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature (m) at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    return WGS84_A * (1.0 - WGS84_E2) / w**3, WGS84_A / w


@dataclass(frozen=True)
class MissionFrame:
    origin_x: float
    origin_y: float

    def pose_of_ned(self, north: float, east: float, down: float, yaw: float) -> Pose:
        return Pose(
            self.origin_x + east, self.origin_y + north, -down, wrap_angle(math.pi / 2 - yaw)
        )

    def ned_of_xy(self, x: float, y: float) -> tuple[float, float]:
        """(north, east) of a mission-frame point."""
        return (y - self.origin_y, x - self.origin_x)

    def xy_of_ned(self, north: float, east: float) -> tuple[float, float]:
        return (self.origin_x + east, self.origin_y + north)


def yaw_of_heading(heading: float) -> float:
    """NED yaw in (-π, π] of a mission heading."""
    yaw = math.remainder(math.pi / 2 - heading, 2 * math.pi)
    return math.pi if yaw == -math.pi else yaw


def setpoint_of_command(
    frame: MissionFrame,
    now: Pose,
    cmd: VehicleCommand,
    then: Pose,
    hold: tuple[float, float] | None,
    z: float,
    limits: tuple[float, float],
) -> Setpoint:
    """The autopilot's setpoint for a unicycle command flown from ``now``: the position
    ``then`` the unicycle reaches one period later (or ``hold``, the mission-frame point
    kept while the command does not translate), altitude ``z``, the heading of ``then``
    as the yaw, and the speed v as feed-forward. ``limits`` = (ū, w̄): a turn or climb
    at its limit goes with its rate as feed-forward; one below it is sized to arrive
    within the period (the core's climb at gap/dt, a strategy's turn at error/dt), so its
    end point is the goal and goes without: the autopilot's controllers close the loop
    there, with no overshoot and no ringing on a vehicle with lag."""
    u_max, w_max = limits
    x, y = hold or then.xy()
    north, east = frame.ned_of_xy(x, y)
    yaw = yaw_of_heading(now.heading)
    v = cmd.v
    w = cmd.w if abs(cmd.w) >= w_max * _AT_LIMIT else 0.0
    u = cmd.u if abs(cmd.u) >= u_max * _AT_LIMIT else 0.0
    return Setpoint(
        north,
        east,
        -z,
        v * math.cos(yaw),
        v * math.sin(yaw),
        -w,
        yaw_of_heading(then.heading),
        -u,
    )


def ned_of_geodetic(home: Geodetic, point: Geodetic) -> tuple[float, float, float]:
    """(north, east, down) of ``point`` in the tangent plane at ``home``."""
    meridian, normal = _radii(home.lat_deg)
    north = math.radians(point.lat_deg - home.lat_deg) * (meridian + home.alt_m)
    east = (
        math.radians(point.lon_deg - home.lon_deg)
        * (normal + home.alt_m)
        * math.cos(math.radians(home.lat_deg))
    )
    return north, east, home.alt_m - point.alt_m


def geodetic_of_ned(home: Geodetic, north: float, east: float, down: float = 0.0) -> Geodetic:
    meridian, normal = _radii(home.lat_deg)
    lat = home.lat_deg + math.degrees(north / (meridian + home.alt_m))
    lon = home.lon_deg + math.degrees(
        east / ((normal + home.alt_m) * math.cos(math.radians(home.lat_deg)))
    )
    return Geodetic(lat, lon, home.alt_m - down)
