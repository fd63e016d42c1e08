"""How a target moves: static, at a constant velocity, or piecewise (walk, stop, walk).

The paper's mobile case (Section 5.1, Fig. 7) moves ten targets "toward the positive
X-axis with a random speed in the range [0, 0.2] m/s": a *group drift*. Here that is a
constant velocity per target, all in one common direction; the speed of each target and
the common direction are drawn by the scenario loader (``[targets] speed_range`` and
``direction_rad``, seeded by the mission seed) into each :class:`BeaconSpec`'s
``velocity``. So :func:`motion_for` needs only two models: :class:`Static` when the
velocity is zero and :class:`ConstantVelocity` otherwise.

Positions are in the mission's east–north frame (metres), times in mission seconds
(``t = 0`` is the mission start, where the target is at ``spec.position``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from shared.errors import RangecoverError
from shared.scenario import BeaconSpec

Vec2 = tuple[float, float]


class MotionError(RangecoverError, ValueError):
    """A motion was asked for, or built from, a value that is not a finite number."""

    def __init__(self, what: str, value: object, rule: str) -> None:
        self.what = what
        self.value = value
        self.rule = rule
        super().__init__(f"motion: {what} = {value!r}: {rule}")


class Motion(Protocol):
    """A target's trajectory: where it is at mission time ``t_s``."""

    def position(self, t_s: float) -> Vec2: ...


@dataclass(frozen=True)
class Static:
    """A target that does not move."""

    at: Vec2

    def __post_init__(self) -> None:
        _check_vec("at", self.at)

    def position(self, t_s: float) -> Vec2:
        _check_time(t_s)
        return self.at


@dataclass(frozen=True)
class ConstantVelocity:
    """A target at ``start`` when ``t_s = t0_s``, moving at ``velocity`` (m/s)."""

    start: Vec2
    velocity: Vec2
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        _check_vec("start", self.start)
        _check_vec("velocity", self.velocity)
        if not math.isfinite(self.t0_s):
            raise MotionError("t0_s", self.t0_s, "must be finite")

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.velocity[0], self.velocity[1])

    def position(self, t_s: float) -> Vec2:
        _check_time(t_s)
        dt = t_s - self.t0_s
        return (self.start[0] + self.velocity[0] * dt, self.start[1] + self.velocity[1] * dt)


@dataclass(frozen=True)
class Piecewise:
    """A target at ``start`` at t = 0 that walks each segment (velocity, duration_s) in
    turn — walk, stop, turn, walk on — and stays where the last one ends."""

    start: Vec2
    segments: tuple[tuple[Vec2, float], ...]

    def __post_init__(self) -> None:
        _check_vec("start", self.start)
        for velocity, duration in self.segments:
            _check_vec("velocity", velocity)
            if not (math.isfinite(duration) and duration > 0):
                raise MotionError("duration_s", duration, "must be finite and > 0")

    def position(self, t_s: float) -> Vec2:
        _check_time(t_s)
        x, y = self.start
        left = max(t_s, 0.0)
        for (vx, vy), duration in self.segments:
            step = min(left, duration)
            x, y = x + vx * step, y + vy * step
            left -= step
            if left <= 0.0:
                break
        return (x, y)


def motion_for(spec: BeaconSpec) -> Static | ConstantVelocity | Piecewise:
    """The motion of a scenario's beacon: its segments if it has some, else static if
    its velocity is zero, else constant velocity from its position at ``t = 0`` (the
    group drift of Fig. 7)."""
    if spec.segments:
        return Piecewise(spec.position, tuple((s.velocity, s.duration_s) for s in spec.segments))
    if spec.velocity == (0.0, 0.0):
        return Static(spec.position)
    return ConstantVelocity(spec.position, spec.velocity)


def _check_vec(what: str, value: Vec2) -> None:
    if len(value) != 2 or not all(math.isfinite(v) for v in value):
        raise MotionError(what, value, "must be two finite numbers")


def _check_time(t_s: float) -> None:
    if not math.isfinite(t_s):
        raise MotionError("t_s", t_s, "must be finite")
