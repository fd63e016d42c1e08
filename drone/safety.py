"""The safety limiter: a geofence the drone never leaves and altitude limits it never
crosses, whatever command the strategy (or anything else) asks for.

Pure: :func:`limit_command` takes the command, the pose, dt, the vehicle limits and the
fence, and returns the command to fly. It predicts the pose with the vehicle's own
integration (:meth:`drone.vehicle.Unicycle.predict`, eq. 1) at a few points along the
step; if any would leave the fence it tries slower forward speeds, and if none is safe
it stops forward motion and turns toward the inside (a turn in place never moves the
drone). Vertical speed is cut so that z stays in [z_min, z_max].

A drone that starts outside the fence (bad configuration, or a fence made smaller) may
only move forward while heading within 45° of the fence's inside point, so it comes back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from drone.vehicle import Pose, Unicycle, VehicleCommand, wrap_angle
from shared.geometry import in_polygon
from shared.scenario import DroneConfig, GeofenceConfig

SUBSTEPS = 8
"""Points checked along one step (the arc of a turn can bulge out between its ends)."""
SLOWER = (0.5, 0.25, 0.125, 0.0625)
BACK_CONE_RAD = math.pi / 4


class CircleFence(NamedTuple):
    x: float
    y: float
    r: float


class PolygonFence(NamedTuple):
    vertices: tuple[tuple[float, float], ...]
    """At least 3 vertices, in order (either direction), not self-intersecting."""


Fence = CircleFence | PolygonFence


@dataclass(frozen=True)
class Limits:
    v_max: float
    u_max: float
    w_max: float
    z_min: float
    z_max: float


def fence_of(config: GeofenceConfig | None) -> Fence | None:
    """The fence of a scenario's ``[geofence]`` (None: no fence)."""
    if config is None:
        return None
    if config.circle is not None:
        return CircleFence(*config.circle)
    if config.polygon is not None:
        return PolygonFence(tuple(config.polygon))
    return None


def limits_of(drone: DroneConfig) -> Limits:
    return Limits(drone.v_max, drone.u_max, drone.w_max, drone.z_min_m, drone.z_max_m)


def contains(fence: Fence, x: float, y: float) -> bool:
    """True when (x, y) is inside the fence or on its boundary."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return False
    if isinstance(fence, CircleFence):
        return math.hypot(x - fence.x, y - fence.y) <= fence.r
    return in_polygon(fence.vertices, x, y)


def inside_point(fence: Fence) -> tuple[float, float]:
    """A point inside the fence to turn toward: the centre, or for a polygon the vertex
    mean if it is inside, else the midpoint of the shortest inner diagonal step."""
    if isinstance(fence, CircleFence):
        return (fence.x, fence.y)
    vs = fence.vertices
    cx = sum(v[0] for v in vs) / len(vs)
    cy = sum(v[1] for v in vs) / len(vs)
    if in_polygon(vs, cx, cy):
        return (cx, cy)
    # A non-convex polygon: the centroid of some ear (triangle of 3 consecutive vertices)
    # that lies inside.
    n = len(vs)
    for i in range(n):
        a, b, c = vs[i - 1], vs[i], vs[(i + 1) % n]
        px, py = (a[0] + b[0] + c[0]) / 3, (a[1] + b[1] + c[1]) / 3
        if in_polygon(vs, px, py):
            return (px, py)
    return vs[0]


def limit_altitude(w: float, z: float, dt: float, limits: Limits) -> float:
    """Vertical speed that keeps z within [z_min, z_max] after dt (and |w| <= w_max)."""
    # A non-finite request means "no vertical speed", which must still bring a drone that
    # is out of [z_min, z_max] back.
    w = max(-limits.w_max, min(limits.w_max, w)) if math.isfinite(w) else 0.0
    if not (dt > 0.0 and math.isfinite(dt)):
        return w
    if z + w * dt > limits.z_max:
        w = max(0.0, (limits.z_max - z) / dt) if z <= limits.z_max else -limits.w_max
    if z + w * dt < limits.z_min:
        w = min(0.0, (limits.z_min - z) / dt) if z >= limits.z_min else limits.w_max
    return w


def limit_command(
    command: VehicleCommand,
    pose: Pose,
    dt: float,
    limits: Limits,
    fence: Fence | None,
) -> VehicleCommand:
    """The command to fly for ``dt`` s from ``pose``: ``command`` itself when it is safe,
    otherwise a slower or turning one that keeps the drone in the fence and in z."""
    w = limit_altitude(command.w, pose.z, dt, limits)
    u = command.u if math.isfinite(command.u) else 0.0
    v = command.v if math.isfinite(command.v) else 0.0
    u = max(-limits.u_max, min(limits.u_max, u))
    v = max(0.0, min(limits.v_max, v))
    if fence is None or v == 0.0:
        return VehicleCommand(u, v, w)
    if not contains(fence, pose.x, pose.y):
        back = _come_back(fence, pose, v, limits)
        return VehicleCommand(back.u, back.v, w)
    vehicle = Unicycle(pose, limits.v_max, limits.u_max, limits.w_max, limits.z_min, limits.z_max)
    for scale in (1.0, *SLOWER):
        candidate = VehicleCommand(u, v * scale, w)
        if _stays_inside(vehicle, candidate, dt, fence):
            return candidate
    return VehicleCommand(_turn_toward(_bearing_error(fence, pose), limits), 0.0, w)


def fly_checked(
    vehicle: Unicycle, command: VehicleCommand, elapsed_s: float, checked_s: float
) -> float:
    """Fly ``command`` — made safe by :func:`limit_command` over ``checked_s`` — for the
    ``elapsed_s`` since it was given, but never for longer than ``checked_s``: past that
    the vehicle holds where it is, as an autopilot whose command has timed out. Whatever
    stalls the control loop (SIGSTOP, a slow tick, a clock jump), the vehicle never flies
    a command beyond the span that was checked against the fence and the altitude limits.
    Returns the seconds held (0.0 unless the loop stalled)."""
    if not (elapsed_s > 0.0 and math.isfinite(elapsed_s)):
        return 0.0
    flown = min(elapsed_s, checked_s) if checked_s > 0.0 else 0.0
    vehicle.apply(command, flown)
    return elapsed_s - flown


def _stays_inside(vehicle: Unicycle, cmd: VehicleCommand, dt: float, fence: Fence) -> bool:
    """Every point of the path flown over ``dt`` is in the fence (and so is every point
    of any shorter flight of it): each point of the path lies within one sub-step's
    length of one of the points checked, so each must be that far inside."""
    if not (dt > 0.0 and math.isfinite(dt)):
        return True
    step = abs(vehicle.limit(cmd).v) * dt / SUBSTEPS
    for k in range(1, SUBSTEPS + 1):
        p = vehicle.predict(cmd, dt * k / SUBSTEPS)
        if inside_by(fence, p.x, p.y) < step:
            return False
    return True


def inside_by(fence: Fence, x: float, y: float) -> float:
    """How far (x, y) is inside the fence: its distance to the boundary, negative outside."""
    if not (math.isfinite(x) and math.isfinite(y)):
        return -math.inf
    if isinstance(fence, CircleFence):
        return fence.r - math.hypot(x - fence.x, y - fence.y)
    vs = fence.vertices
    edge = min(_to_segment(x, y, vs[i - 1], vs[i]) for i in range(len(vs)))
    return edge if in_polygon(vs, x, y) else -edge


def _to_segment(x: float, y: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else ((x - a[0]) * dx + (y - a[1]) * dy) / length2
    t = min(1.0, max(0.0, t))
    return math.hypot(x - (a[0] + t * dx), y - (a[1] + t * dy))


def _bearing_error(fence: Fence, pose: Pose) -> float:
    tx, ty = inside_point(fence)
    bearing = math.atan2(ty - pose.y, tx - pose.x)
    return wrap_angle(bearing - pose.heading + math.pi) - math.pi


def _turn_toward(error: float, limits: Limits) -> float:
    """Full turn rate toward the inside point, ``error`` rad off the heading."""
    return limits.u_max if error >= 0.0 else -limits.u_max


def _come_back(fence: Fence, pose: Pose, v: float, limits: Limits) -> VehicleCommand:
    """Outside the fence: forward only while heading roughly toward its inside point."""
    error = _bearing_error(fence, pose)
    if abs(error) <= BACK_CONE_RAD:
        return VehicleCommand(0.0, v if v > 0.0 else limits.v_max, 0.0)
    return VehicleCommand(_turn_toward(error, limits), 0.0, 0.0)


__all__ = [
    "CircleFence",
    "Fence",
    "Limits",
    "PolygonFence",
    "contains",
    "fence_of",
    "inside_by",
    "inside_point",
    "limit_altitude",
    "limit_command",
    "limits_of",
]
