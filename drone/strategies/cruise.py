"""Cruising, for a group too spread for the footprint at z_max (Mode CRUISING in the
core): the drone climbs to z_max and orbits the (moving) centre on the ring(s) that
sweep the footprint over the whole circle; every target is in view at least once per
``revisit_s``."""

from __future__ import annotations

import math
from dataclasses import replace

from drone.strategies.base import Plan, Point, StrategyConfig
from drone.strategies.pursuit_config import PursuitConfig
from drone.strategies.steering import orbit, wrap
from drone.vehicle import Pose


class Cruise:
    """The cruising state of one strategy: whether it cruises, and on which ring."""

    def __init__(self, config: StrategyConfig, params: PursuitConfig) -> None:
        self.config = config
        self.params = params
        self.active = False
        """The drone cruises (the group, with its margin, is wider than the footprint)."""
        self._ring = 0
        self._swept = 0.0
        self._bearing: float | None = None

    def need(self, r: float, uncertainty: float) -> float:
        """The radius the camera must cover: the circle's plus ``cover_sigmas`` times the
        uncertainty (none while it is unknown)."""
        return r + self.params.cover_sigmas * (uncertainty if math.isfinite(uncertainty) else 0.0)

    def too_spread(self, r: float, uncertainty: float) -> bool:
        """Whether the circle, with its margin, is wider than the footprint at z_max
        (with hysteresis: once cruising, until it fits ``cruise_release`` of it)."""
        need = self.need(r, uncertainty)
        cover = self.config.max_footprint_m
        self.active = need > cover * (self.params.cruise_release if self.active else 1.0)
        if not self.active:
            self._ring, self._swept, self._bearing = 0, 0.0, None
        return self.active

    def rings(self, need_m: float) -> list[float]:
        """Orbit radii that sweep the footprint (radius R at z_max) over a circle of
        radius ``need_m``. While need ≤ 1.8 R one ring covers the whole disc (the
        footprint reaches from past the rim to past the centre): at need − R plus a
        quarter of the spare width 2R − need, so the rim is not just grazed. A wider
        group takes concentric rings 1.8 R apart (10 % overlap), outermost first."""
        cover = self.config.max_footprint_m
        least = max(self.params.min_orbit_m, self.config.drone.v_max / self.config.drone.u_max)
        width = 1.8 * cover
        count = max(1, math.ceil(need_m / width - 1e-9))
        if count == 1:
            return [max(need_m - cover + 0.25 * (2.0 * cover - need_m), least)]
        return [max(need_m - 0.9 * cover - width * i, least) for i in range(count)]

    def revisit_s(self, need_m: float, drift_mps: float = 0.0) -> float:
        """Longest time between two views of any target while cruising: one cycle of
        the rings (laps, and the radial moves between them) at the speed the drone has
        over a centre drifting at ``drift_mps``."""
        rings = self.rings(need_m)
        cover = self.config.max_footprint_m
        path = sum(2.0 * math.pi * rho for rho in rings) + 2.0 * (len(rings) - 1) * 1.8 * cover
        return path / max(self.config.drone.v_max - drift_mps, 1e-3)

    def plan(
        self, pose: Pose, center: Point, r: float, uncertainty: float, drift: Point, base: Plan
    ) -> Plan:
        """The paper's cruising mode: orbit the centre at z_max on the current ring."""
        need = self.need(r, uncertainty)
        rings = self.rings(need)
        self._ring %= len(rings)
        rho = rings[self._ring]
        bearing = math.atan2(pose.y - center[1], pose.x - center[0])
        on_ring = abs(math.dist(pose.xy(), center) - rho) < 0.25 * self.config.max_footprint_m
        if on_ring and self._bearing is not None:
            self._swept += abs(wrap(bearing - self._bearing))
            if self._swept >= 2.0 * math.pi:
                self._ring, self._swept = (self._ring + 1) % len(rings), 0.0
        self._bearing = bearing if on_ring else None
        command = orbit(self.config.drone, self.config.dt_s, pose, center, rho, drift)
        return replace(
            base,
            command=command,
            cruising=True,
            altitude_m=self.config.drone.z_max_m,
            revisit_s=self.revisit_s(need, math.hypot(*drift)),
        )
