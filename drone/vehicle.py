"""The flying robot's motion model: the unicycle of the paper's eq. (1).

    ẋ = v cos θ,   ẏ = v sin θ,   θ̇ = u,   ż = w

with |u| ≤ ū, 0 ≤ v ≤ v̄, |w| ≤ w̄ and z kept in [z_min, z_max]; the four equations
hold at once, so the drone may climb while it flies (the paper's Algorithm 1 only
commands w once it has stopped, and its strategy still does so). A command is held
constant over one control period and integrated exactly: a straight segment when
u ≈ 0, a circular arc of radius v/u otherwise, and z moving at w. A non-finite
component of a command counts as 0 (stop), never as a crash.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.scenario import DroneConfig

TAU = 2.0 * math.pi
_STRAIGHT = 1e-9
"""Below this |u·dt| (rad) the arc is integrated as a straight line."""


@dataclass(frozen=True)
class Pose:
    """Position (m, mission frame) and heading (rad, in [0, 2π))."""

    x: float
    y: float
    z: float
    heading: float

    def xy(self) -> tuple[float, float]:
        return (self.x, self.y)

    def xyz(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)


@dataclass(frozen=True)
class VehicleCommand:
    """Angular velocity u (rad/s), horizontal speed v (m/s), vertical speed w (m/s)."""

    u: float
    v: float
    w: float


STOP = VehicleCommand(0.0, 0.0, 0.0)


def _finite_or_zero(value: float) -> float:
    return value if math.isfinite(value) else 0.0


def _clip(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def wrap_angle(angle: float) -> float:
    """``angle`` in [0, 2π)."""
    wrapped = math.fmod(angle, TAU)
    if wrapped < 0.0:
        wrapped += TAU
    return 0.0 if wrapped >= TAU else wrapped


class Unicycle:
    """The simulated vehicle: holds the true pose and applies commands over dt."""

    @classmethod
    def for_drone(cls, drone: DroneConfig, pose: Pose | None = None) -> Unicycle:
        """The vehicle of ``[drone]``, at ``pose`` (default: its start, at the
        navigation altitude and heading)."""
        start = pose or Pose(drone.start[0], drone.start[1], drone.altitude_m, drone.heading_rad)
        return cls(start, drone.v_max, drone.u_max, drone.w_max, drone.z_min_m, drone.z_max_m)

    def __init__(
        self,
        pose: Pose,
        v_max: float,
        u_max: float,
        w_max: float,
        z_min: float,
        z_max: float,
    ) -> None:
        if not (v_max > 0 and u_max > 0 and w_max > 0 and z_min <= z_max):
            raise ValueError(
                f"vehicle limits must be positive and z_min <= z_max: v_max={v_max}, "
                f"u_max={u_max}, w_max={w_max}, z_min={z_min}, z_max={z_max}"
            )
        self.v_max = v_max
        self.u_max = u_max
        self.w_max = w_max
        self.z_min = z_min
        self.z_max = z_max
        self._pose = Pose(pose.x, pose.y, _clip(pose.z, z_min, z_max), wrap_angle(pose.heading))

    @property
    def pose(self) -> Pose:
        return self._pose

    def limit(self, cmd: VehicleCommand) -> VehicleCommand:
        """The command the vehicle actually flies: each component clamped to its limit."""
        w = _clip(_finite_or_zero(cmd.w), -self.w_max, self.w_max)
        u = _clip(_finite_or_zero(cmd.u), -self.u_max, self.u_max)
        v = _clip(_finite_or_zero(cmd.v), 0.0, self.v_max)
        return VehicleCommand(u, v, w)

    def predict(self, cmd: VehicleCommand, dt: float) -> Pose:
        """The pose after flying ``cmd`` for ``dt`` seconds, without moving."""
        if not (dt > 0.0 and math.isfinite(dt)):
            return self._pose
        c = self.limit(cmd)
        p = self._pose
        z = _clip(p.z + c.w * dt, self.z_min, self.z_max) if c.w != 0.0 else p.z
        turn = c.u * dt
        if abs(turn) < _STRAIGHT:
            x = p.x + c.v * dt * math.cos(p.heading)
            y = p.y + c.v * dt * math.sin(p.heading)
        else:
            radius = c.v / c.u
            x = p.x + radius * (math.sin(p.heading + turn) - math.sin(p.heading))
            y = p.y - radius * (math.cos(p.heading + turn) - math.cos(p.heading))
        return Pose(x, y, z, wrap_angle(p.heading + turn))

    def apply(self, cmd: VehicleCommand, dt: float) -> Pose:
        """Fly ``cmd`` for ``dt`` seconds and return the new pose."""
        self._pose = self.predict(cmd, dt)
        return self._pose
