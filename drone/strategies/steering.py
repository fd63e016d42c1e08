"""Steering of the pursuit strategy: go to a point, circle a (moving) point, follow one;
the orbit's breathing radius and climb.

Pure functions of the drone's limits (``[drone]``), the control period and the pose: the
unicycle of eq. (1) turned toward a heading at up to ū, at up to v̄.
"""

from __future__ import annotations

import math

from drone.vehicle import STOP, Pose, VehicleCommand
from shared.geometry import Point
from shared.scenario import DroneConfig

ALIGNED_RAD = 0.02
"""Heading error below which the final approach goes straight (≈ 1 mm per 5 cm)."""


def wrap(angle: float) -> float:
    """``angle`` in [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def goto(drone: DroneConfig, dt: float, pose: Pose, target: Point) -> VehicleCommand:
    """Turn toward ``target`` and close in.

    Far off, turn while moving (the arc costs less than stopping to turn). Within a
    turning radius v̄/ū a moving turn would circle the point, so turn on the spot
    until aligned, then go straight, arriving exactly within one period.
    """
    dx, dy = target[0] - pose.x, target[1] - pose.y
    distance = math.hypot(dx, dy)
    error = wrap(math.atan2(dy, dx) - pose.heading)
    u = max(-drone.u_max, min(drone.u_max, error / dt))
    if distance > drone.v_max / drone.u_max:
        v = drone.v_max * math.cos(error) if abs(error) < 0.5 * math.pi else 0.0
        return VehicleCommand(u, v, 0.0)
    if abs(error) > ALIGNED_RAD:
        return VehicleCommand(u, 0.0, 0.0)
    return VehicleCommand(u, min(drone.v_max, distance / dt), 0.0)


def orbit(
    drone: DroneConfig,
    dt: float,
    pose: Pose,
    center: Point,
    radius: float,
    drift: Point = (0.0, 0.0),
) -> VehicleCommand:
    """Circle ``center`` counter-clockwise at ``radius`` (a guiding vector field),
    in the frame of a centre moving at ``drift`` (m/s)."""
    dx, dy = pose.x - center[0], pose.y - center[1]
    out = math.hypot(dx, dy)
    heading = math.atan2(dy, dx) + 0.5 * math.pi + math.atan2(out - radius, 0.7)
    ux, uy = math.cos(heading), math.sin(heading)
    # Ground velocity drift + a·u of magnitude v̄ (a > 0 while |drift| < v̄).
    along = drift[0] * ux + drift[1] * uy
    disc = along * along - (drift[0] ** 2 + drift[1] ** 2) + drone.v_max**2
    a = -along + math.sqrt(max(disc, 0.0))
    heading = math.atan2(drift[1] + a * uy, drift[0] + a * ux)
    error = wrap(heading - pose.heading)
    return VehicleCommand(max(-drone.u_max, min(drone.u_max, error / dt)), drone.v_max, 0.0)


def follow(
    drone: DroneConfig, dt: float, pose: Pose, center: Point, velocity: Point, tau: float
) -> VehicleCommand:
    """Track a moving ``center``: its ``velocity`` as feed-forward plus a position loop
    of time constant ``tau``."""
    vx = velocity[0] + (center[0] - pose.x) / tau
    vy = velocity[1] + (center[1] - pose.y) / tau
    speed = math.hypot(vx, vy)
    if speed < 1e-9:
        return STOP
    error = wrap(math.atan2(vy, vx) - pose.heading)
    u = max(-drone.u_max, min(drone.u_max, error / dt))
    v = min(drone.v_max, speed) * max(0.0, math.cos(error))
    return VehicleCommand(u, v, 0.0)


def breathing_radius(
    orbit: float, least: float, elapsed_s: float, decorrelation_m: float, v_max: float
) -> float:
    """The orbit's radius ``elapsed_s`` into it: ``orbit``, or on a radio whose shadowing
    is correlated (``decorrelation_m`` > 0) between 0.3 and 0.9 of it every three laps
    (at least ``least``), so that the orbit keeps reading over new ground (a fixed orbit
    revisits places whose field it has read, and adds little)."""
    if decorrelation_m <= 0.0:
        return orbit
    lap = 2.0 * math.pi * orbit / v_max
    phase = 2.0 * math.pi * elapsed_s / (3.0 * lap)
    return max(least, orbit * (0.6 - 0.3 * math.cos(phase)))


def lap_climb(orbit: float, elapsed_s: float, decorrelation_m: float, v_max: float) -> float:
    """Extra altitude ``elapsed_s`` into an orbit: one decorrelation length up and down
    every second lap, so each lap reads at places the last one did not (none on a radio
    whose shadowing is not correlated: a place is then as good as another)."""
    lap = 2.0 * math.pi * orbit / v_max
    phase = 2.0 * math.pi * elapsed_s / (2.0 * lap)
    return 0.5 * decorrelation_m * (1.0 - math.cos(phase))
