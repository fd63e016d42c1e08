"""The strategy ``paper``: Algorithm 1 of Lyu, Zhao & Huang (2022), as written.

Every step (Algorithm 1):
  1. sort the ranges farthest first; estimate the positions of the k farthest (k = 5);
  2. if condition (7) or (8) holds: u = v = 0, and the altitude of eq. (2) with r = d1;
  3. else u from eq. (6) with d = d1, ḋ = ḋ1 (the farthest target, re-chosen every
     step), v = v̄.

Eq. (6):  u = sgn{ḋ + Λ(d − d0)}·ū,  Λ(β) = γβ if |β| ≤ δ else sgn(β)·γδ,
sgn(0) = 0. Conditions, with the paper's threshold on the equalities ("the gap between
the two distances is smaller than the given threshold"):
  (7) d1 = d2 = ½‖s1 − s2‖ and d_j < d1 for j ≥ 3;
  (8) d1 = … = d_q > d_j (j > q), q ≥ 3, and some three of s1 … s_q form a non-obtuse
      triangle.
For a mobile group (``StrategyConfig.mobile``) the paper's follow mode: the law alone,
no estimates, no stop.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence

from drone.strategies.base import Plan, Point, Strategy, View
from drone.vehicle import STOP, VehicleCommand
from shared.geometry import is_obtuse


def sgn(value: float) -> float:
    """The paper's sgn: 1, 0 or −1."""
    return 1.0 if value > 0.0 else -1.0 if value < 0.0 else 0.0


def saturation(beta: float, gamma: float, delta: float) -> float:
    """Λ(β) = γβ if |β| ≤ δ, else sgn(β)·γδ."""
    return gamma * beta if abs(beta) <= delta else sgn(beta) * gamma * delta


def navigation_law(
    d: float, d_dot: float, d0: float, gamma: float, delta: float, u_max: float
) -> float:
    """Eq. (6): the angular velocity that steers toward the target at range d."""
    return sgn(d_dot + saturation(d - d0, gamma, delta)) * u_max


def condition_7(
    distances: Sequence[float], s1: Point | None, s2: Point | None, threshold: float
) -> bool:
    """(7): the two farthest are a diameter of the circle of radius d1 round the drone."""
    if len(distances) < 2 or s1 is None or s2 is None:
        return False
    d1, d2 = distances[0], distances[1]
    half = 0.5 * math.dist(s1, s2)
    equal = abs(d1 - d2) <= threshold and abs(d1 - half) <= threshold
    equal = equal and abs(d2 - half) <= threshold
    return equal and all(d < d1 for d in distances[2:])


def condition_8(
    distances: Sequence[float], positions: Sequence[Point | None], threshold: float
) -> bool:
    """(8): q ≥ 3 farthest at equal range, some three of them a non-obtuse triangle.

    ``positions`` are the estimates of the farthest targets, in the order of
    ``distances``; only the estimated ones (at most k) can be on the circle.
    """
    if len(distances) < 3:
        return False
    d1 = distances[0]
    q = 0
    while q < min(len(distances), len(positions)) and d1 - distances[q] <= threshold:
        q += 1
    if q < 3:
        return False
    on_circle = positions[:q]
    if any(p is None for p in on_circle):
        return False
    points = [p for p in on_circle if p is not None]
    return any(not is_obtuse(a, b, c) for a, b, c in itertools.combinations(points, 3))


class PaperStrategy(Strategy):
    name = "paper"
    summary = "Algorithm 1 of the paper as written (eq. 6 toward the farthest, stop on (7)/(8))"

    def plan(self, view: View) -> Plan:
        if not view.ranges:
            return Plan(command=STOP)
        nav, drone = self.config.navigation, self.config.drone
        farthest, first = view.ranges[0]
        if not self.config.mobile:
            top = [b for b, _ in view.ranges[: nav.k_estimates]]
            estimates: Mapping[str, Point | None] = view.locator.estimates(top)
            distances = [r.d for _, r in view.ranges]
            positions = [estimates[b] for b in top]
            s1 = positions[0]
            s2 = positions[1] if len(positions) > 1 else None
            thr = nav.stop_threshold_m
            if condition_7(distances, s1, s2, thr) or condition_8(distances, positions, thr):
                return Plan(
                    command=STOP,
                    farthest=farthest,
                    converged=True,
                    altitude_m=self.config.altitude_for(first.d),
                    center=view.pose.xy(),
                    radius_m=first.d,
                    estimates=estimates,
                )
        else:
            estimates = {}
        u = navigation_law(first.d, first.rate, nav.d0_m, nav.gamma, nav.delta, drone.u_max)
        return Plan(
            command=VehicleCommand(u, drone.v_max, 0.0), farthest=farthest, estimates=estimates
        )
