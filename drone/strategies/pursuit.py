"""The strategy ``pursuit`` (the default): fly to the Welzl centre of the estimates.

The paper steers toward the farthest target with a sliding-mode law and stops when
conditions (7)/(8) certify the centre; measured, that orbits ~1.5 m off the optimum and
rarely stops (README). Here the drone estimates *every* target's position from its
RSSI history (:mod:`drone.tracking`) and flies to the centre of the smallest circle
around the estimates, which is the optimum itself once the estimates are right.

**A static group.** Each target's fit comes with a covariance (and, where its data
leave one open, a rival basin); its 95 % region reaches |μ − p| + 2.448·√λ_max from the
drone (:mod:`drone.strategies.coverage`).

- *exploring*: until every target is placed and the widest region is within
  ``cover_gate``·r, the drone stays at its navigation altitude, where readings carry the
  most horizontal information, and heads for the estimated centre; where the tracker
  finds the readings independent from place to place (no correlated field), it gathers
  them at z_min until certain instead, and covers only then;
- *covering*: then it holds the altitude whose footprint contains every region and
  descends as they shrink; a group found standing after it walked is covered so from
  the start with ``[drone] after_stop = "cover"`` (it stays in view, and a walk resumed
  is told later from the readings taken higher up);
- both orbit the centre at ``orbit_share``·r; where the tracker finds the shadowing
  correlated, the radius breathes (0.3–0.9 of that every three laps) and the drone
  climbs one correlation length every second lap, so each lap reads at new places;
- *certain*: once the deciding fixes' spread is below ``certainty``·r, or has improved by
  less than ``plateau_gain`` over ``plateau_s`` of orbiting (the data, not a clock,
  decide), or after ``explore_budget_s``: go to the centre and stop there
  (``converged``), asking for the altitude that covers every region from where it
  stopped. ``confidence`` is the probability, under the fits' Gaussians, that every
  target is in that footprint.

**A moving group** (the tracker's detector finds one walking, :mod:`drone.motion_state`;
the declaration is its initial state): never stop. Each target is fitted with a
constant-velocity model by maximum likelihood (:mod:`drone.motion_fit`). While the fixes
are uncertain (or for at most ``mobile_budget_s``) the drone orbits the moving centre at
``mobile_orbit_m`` in its moving frame (the bearings a straight follow would not give),
at the navigation altitude until the deciding fixes' spread is below ``follow_gate``·r;
then, and once it has held the group in view, the footprint holds every fit at
``follow_sigmas`` of its spread along the line from the drone
(:mod:`drone.strategies.following`; climbing at once, descending only past
``descend_hold_m``), and the drone follows the centre with its velocity as feed-forward.

**Too spread** (the circle plus its margin wider than the footprint at z_max): cruise
(:mod:`drone.strategies.cruise`).

Before the first fix (the first few tenths of a second) the drone turns at ū while
moving at v̄: the arc gives the fits their first geometry. Inputs are the tracker's
estimates, the drone's own pose and time — never true positions.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np

from drone.strategies.base import Plan, Point, Strategy, StrategyConfig, View
from drone.strategies.coverage import K95, BestView, confidence, reach, region_radius
from drone.strategies.cruise import Cruise
from drone.strategies.estimates import BeliefMap, PointMap, WarmCircle
from drone.strategies.fixes import deciding_sd, gated, range_checked
from drone.strategies.following import radial_reach, stand_ins, walked_on
from drone.strategies.pursuit_config import PursuitConfig
from drone.strategies.steering import breathing_radius, follow, goto, lap_climb, orbit
from drone.tracking import GroupTracker, Snapshot, TrackerConfig
from drone.vehicle import STOP, Pose, VehicleCommand
from shared.radio import RadioModel


class PursuitStrategy(Strategy):
    name = "pursuit"
    summary = (
        "fly to the Welzl centre of every target's fit (position and offsets by GLS;"
        " a moving group: constant-velocity maximum likelihood); cruise if too spread"
    )

    def __init__(self, config: StrategyConfig, params: PursuitConfig | None = None) -> None:
        super().__init__(config)
        self.params = params or PursuitConfig()
        self._tracker = GroupTracker(
            RadioModel.from_config(config.radio),
            TrackerConfig(mobile=config.mobile, position_sd_m=config.position_sd_m),
        )
        self._circle = WarmCircle()
        self._ahead = WarmCircle()
        self._committed = self._orbiting = False
        self._cruise = Cruise(config, self.params)
        self._wide = BestView()
        self._start_s: float | None = None
        self._first_s: float | None = None
        self._uncertainties: deque[tuple[float, float]] = deque()
        self._covering = False
        self._held_z: float | None = None
        self._holding_view = False
        """The drone has held the group in view (covering it, or following it with the
        camera): from then on a group that stops or walks on stays in view."""
        self._noise_changes = 0
        self._motion_changes = 0
        self.budget_spent = False
        """The exploration budget ran out before the estimates were certain."""
        self.plateaued = False
        """The stop was decided by the plateau of the deciding fixes' spread."""

    def _t0(self, view: View) -> float:
        if self._start_s is None:
            self._start_s = view.t_s
        return self._start_s

    def make_tracker(self) -> GroupTracker:
        return self._tracker

    @property
    def moving(self) -> bool:
        return self._tracker.moving

    def motion_states(self) -> dict[str, bool]:
        snap = self._tracker.snapshot()
        if len(snap.moving) != len(snap.ids):
            return {}
        return dict(zip(snap.ids, snap.moving.tolist(), strict=True))

    def _restart(self, t_s: float) -> None:
        """The group stopped or walked on: the plan starts afresh from now (its budget,
        the commitment, the orbit, the plateau); the circle stays warm."""
        self._start_s = t_s
        self._committed = self._orbiting = self._covering = False
        self._uncertainties.clear()
        self._held_z = None
        self._wide.reset()
        self.plateaued = self.budget_spent = False

    def plan(self, view: View) -> Plan:
        with np.errstate(all="ignore"):
            return self._plan(view)

    def _plan(self, view: View) -> Plan:
        snap = self._tracker.snapshot()
        if not snap.ids:
            return Plan(command=STOP)
        table = view.table
        if table is not None:
            farthest = table.farthest()
        else:
            farthest = view.ranges[0][0] if view.ranges else None
        changes = self._tracker.motion_changes
        if changes != self._motion_changes:
            self._motion_changes = changes
            self._restart(view.t_s)
        moving = self._tracker.moving
        if moving:
            points = gated(snap, view, self.params.gate_sigmas, snap.trusted & ~stand_ins(snap))
            points = points + self._walked(snap)[0]
        else:
            points = range_checked(snap, view.pose, self._tracker.range_log_sd())
        have = np.isfinite(points).all(axis=1)
        missing = not have.all()
        if self._first_s is None:
            self._first_s = view.t_s
        waited = view.t_s - self._first_s >= self.params.fixless_grace_s
        if not have.any() or (missing and not waited):
            # No fix yet for some beacon: an arc at full speed and turn rate gives the
            # fits their first geometry.
            drone = self.config.drone
            return Plan(VehicleCommand(drone.u_max, drone.v_max, 0.0), farthest=farthest)
        estimates = PointMap(snap, points)
        if missing:
            # A beacon still without a fix after the grace period (heard too rarely,
            # too little geometry) does not stall the others: plan with the fixed ones,
            # and never count as certain while it lasts.
            snap = snap.subset(have)
            points = points[have]
        circle = self._circle(points)
        center = (circle.x, circle.y)
        base = Plan(
            STOP,
            farthest=farthest,
            center=center,
            radius_m=circle.r,
            estimates=estimates,
            beliefs=BeliefMap(snap),
        )
        if moving:
            return self._plan_mobile(view, snap, points, circle.r, base, missing)
        return self._plan_static(view, snap, points, circle.r, base, missing)

    def _plan_static(
        self, view: View, snap: Snapshot, points: np.ndarray, r: float, base: Plan, missing: bool
    ) -> Plan:
        """Go to the centre at once with every target's 95 % region in the footprint,
        gather readings on an orbit (and climbs) sized to the decorrelation length
        until the data stop improving the deciding fixes, then stop over the centre at
        the altitude that covers every region."""
        assert base.center is not None
        self._t0(view)  # the budget and the orbit's phases count from the first plan
        center = base.center
        uncertainty = math.inf if missing else deciding_sd(snap, points, center, r, True)
        certain = self._certain(view.t_s, uncertainty, r)
        # Too spread is known before the fixes are certain once even the circle less
        # the deciding fixes' 95 % spread is wider than the footprint at z_max.
        surely = r - K95 * uncertainty > self.config.max_footprint_m
        if (surely or self._cruise.active) and self._cruise.too_spread(r, uncertainty):
            return self._cruise.plan(view.pose, center, r, uncertainty, (0.0, 0.0), base)
        here = view.pose.xy()
        if certain and self._cover_need(snap, points, center) > self.config.max_footprint_m:
            return self._hold_wide(view, snap, points, center, base)
        distance = math.dist(here, center)
        orbit = self._orbit_radius(r, view.t_s)
        # Approach first (the straight leg already adds geometry); orbit only if the
        # drone reaches the rough centre still uncertain, until it is certain.
        self._orbiting = not certain and (self._orbiting or distance < 0.25 * orbit)
        arrive = max(self.params.arrive_tol_m, self.config.position_tol_m)
        if math.isfinite(uncertainty):
            arrive = max(arrive, self.params.arrive_share * uncertainty)
        if certain and not self._orbiting and distance <= arrive:
            # The footprint is centred under the drone, not on the estimated centre.
            z = self._cover_altitude(snap, points, here)
            self._holding_view = True
            plan = replace(base, converged=True, altitude_m=z)
            return replace(plan, confidence=self._confidence(snap, points, here, view.pose.z))
        if self._orbiting:
            command = self._orbit(view.pose, center, orbit)
        else:
            command = self._goto(view.pose, center)
        z = self._gather_z(snap, points, here, r)
        if self._orbiting:
            z += self._climb(view.t_s, orbit)
        z = min(z, self.config.drone.z_max_m)
        plan = replace(base, command=command, altitude_m=z)
        return replace(plan, confidence=self._confidence(snap, points, here, view.pose.z))

    def _gather_z(self, snap: Snapshot, points: np.ndarray, here: Point, r: float) -> float:
        """Where a static group's readings are gathered until the fixes are certain
        (before an orbit's climb): low while that informs most, else covering."""
        if self._tracker.stopped_walking and self.config.drone.after_stop == "cover":
            # The group stays in view while the fresh fit gathers (stop_and_go at 2 dB,
            # noise seeds 1-50, the 33 runs that find the stop: all in view 76–100 % of
            # the mission against 22–60 %; a walk resumed is followed 25–40 s after, two
            # never, against 6–37 s).
            self._holding_view = True
            return self._cover_altitude(snap, points, here)
        if self._tracker.readings_independent:
            # Readings independent from place to place: each one's horizontal information
            # grows as the altitude falls (g²/D⁴), so gather them at z_min until certain
            # and only then climb to cover. Not on a correlated field, where readings
            # low down left fits metres off (field preset, m = 10, seed 1: 22 m median).
            return self.config.drone.z_min_m
        if self._exploring(snap, r):
            # Stay low where the readings carry the most horizontal information
            # (∂D/∂h = h/D shrinks with altitude) until every target is placed and its
            # region is small enough to hold in a footprint of ``cover_gate``·r: wide
            # regions are no reason to climb away from what would narrow them.
            return self.config.drone.altitude_m
        self._holding_view = True
        return self._cover_altitude(snap, points, here)

    def _cover_need(self, snap: Snapshot, points: np.ndarray, at: Point) -> float:
        """The footprint radius that holds every region from over ``at``."""
        return float(self._reach(snap, points, at).max()) + self.params.cover_floor_m

    def _hold_wide(
        self, view: View, snap: Snapshot, points: np.ndarray, center: Point, base: Plan
    ) -> Plan:
        """Settled, but the regions are wider than the footprint at z_max: at z_max, in
        CRUISING, over the place where every target is most likely in view — the drone
        says it cannot certify coverage (its ``confidence`` says how likely every target
        is in view) rather than claim it."""
        here = view.pose.xy()
        z = self.config.drone.z_max_m
        radius = z * math.tan(0.5 * self.config.drone.camera_fov_rad)
        regions = (points, snap.cov, snap.placed, radius, snap.rivals)
        goal = self._wide(view.t_s, *regions, center, here)
        command = self._goto(view.pose, goal) if math.dist(here, goal) > 0.05 else STOP
        plan = replace(base, command=command, cruising=True, altitude_m=z)
        return replace(plan, confidence=self._confidence(snap, points, here, view.pose.z))

    def _certain(self, t_s: float, uncertainty: float, r: float) -> bool:
        """Whether the deciding fixes are settled: below ``certainty``·r, or improving
        by less than ``plateau_gain`` over ``plateau_s`` (the data, not a clock, say the
        readings add no more), or after the budget (and then :attr:`budget_spent`)."""
        threshold = self.params.certainty * max(r, 1.0)
        if self._committed:
            self._committed = uncertainty < self.params.release * threshold
        else:
            self._committed = uncertainty < threshold
        if self.plateaued:
            self._committed = True
        history = self._uncertainties
        changes = self._tracker.noise_model_changes
        if changes != self._noise_changes:
            # a new noise model restates every spread: the plateau starts again
            self._noise_changes = changes
            history.clear()
        # The plateau counts only while the drone gathers readings on its orbit: a
        # straight approach improves the fixes in steps, not steadily.
        if math.isfinite(uncertainty) and self._orbiting:
            history.append((t_s, uncertainty))
            while len(history) > 2 and history[1][0] <= t_s - self.params.plateau_s:
                history.popleft()
            t0, u0 = history[0]
            if (
                t_s - t0 >= self.params.plateau_s - 1e-9
                and uncertainty > (1.0 - self.params.plateau_gain) * u0
            ):
                self._committed = self.plateaued = True
        if not self._committed and t_s - (self._start_s or t_s) >= self.params.explore_budget_s:
            self._committed = self.budget_spent = True
        return self._committed

    def _exploring(self, snap: Snapshot, r: float) -> bool:
        """Whether the drone still gathers readings low rather than covering: some
        target is not placed, or the widest 95 % region reaches further than
        ``cover_gate``·r (with hysteresis: back to exploring past twice that)."""
        if not snap.placed.all():
            self._covering = False
            return True
        spread = region_radius(snap.cov)
        apart = np.hypot(*(snap.rivals - snap.positions).T)
        region = float(np.max(np.where(np.isfinite(apart), apart + spread, spread)))
        limit = self.params.cover_gate * max(r, 1.0)
        self._covering = region <= (2.0 * limit if self._covering else limit)
        return not self._covering

    def _orbit_radius(self, r: float, t_s: float) -> float:
        p, elapsed = self.params, t_s - (self._start_s or t_s)
        orbit = min(max(p.min_orbit_m, p.orbit_share * r), p.max_orbit_m)
        length, v = self._tracker.decorrelation_m, self.config.drone.v_max
        return breathing_radius(orbit, p.min_orbit_m, elapsed, length, v)

    def _climb(self, t_s: float, orbit: float) -> float:
        elapsed = t_s - (self._start_s or t_s)
        return lap_climb(orbit, elapsed, self._tracker.decorrelation_m, self.config.drone.v_max)

    def _reach(self, snap: Snapshot, points: np.ndarray, here: Point) -> np.ndarray:
        factor = math.exp(K95 * self._tracker.range_log_sd())
        return reach(points, snap.cov, snap.placed, here, snap.ranges, factor, snap.rivals)

    def _cover_altitude(self, snap: Snapshot, points: np.ndarray, here: Point) -> float:
        """The altitude whose footprint holds every target's 95 % region (and
        ``cover_floor_m`` more: even a noise-free estimate of the circle is a fraction of
        a millimetre small)."""
        need = float(self._reach(snap, points, here).max()) + self.params.cover_floor_m
        return self.config.altitude_for(need)

    def confidence_now(self, pose: Pose) -> float | None:
        """P(every target in the footprint of ``pose``) under the tracker's estimates
        now (a static group's estimates keep improving while the drone hovers)."""
        with np.errstate(all="ignore"):
            snap = self._tracker.snapshot()
            if not snap.ids:
                return None
            points = range_checked(snap, pose, self._tracker.range_log_sd())
            return self._confidence(snap, points, pose.xy(), pose.z)

    def _confidence(
        self, snap: Snapshot, points: np.ndarray, here: Point, altitude: float
    ) -> float | None:
        """The claim at ``altitude`` over ``here``: always the drone's own altitude (a
        claim about the footprint it is still climbing to would say more than it knows)."""
        radius = altitude * math.tan(0.5 * self.config.drone.camera_fov_rad)
        return confidence(points, snap.cov, snap.placed, here, radius, snap.rivals)

    # -- estimates -----------------------------------------------------------------

    def _plan_mobile(
        self,
        view: View,
        snap: Snapshot,
        points: np.ndarray,
        r: float,
        base: Plan,
        missing: bool = False,
    ) -> Plan:
        """Orbit the moving centre until the fixes are certain (or the budget is spent),
        then follow it."""
        assert base.center is not None
        center = base.center
        uncertainty = math.inf if missing else deciding_sd(snap, points, center, r)
        threshold = self.params.mobile_certainty * max(r, 1.0)
        limit = threshold * (self.params.release if self._committed else 1.0)
        self._committed = uncertainty < limit
        if view.t_s - self._t0(view) >= self.params.mobile_budget_s:
            self._committed = True
        velocity = self._center_velocity(snap, points, center)
        if (self._committed or self._cruise.active) and self._cruise.too_spread(r, uncertainty):
            return self._cruise.plan(view.pose, center, r, uncertainty, velocity, base)
        orbit = self.params.mobile_orbit_m
        distance = math.dist(view.pose.xy(), center)
        self._orbiting = not self._committed and (self._orbiting or distance < 0.5 * orbit)
        if self._orbiting:
            plan = replace(base, command=self._orbit(view.pose, center, orbit, velocity))
        else:
            tau = self.params.follow_time_s
            command = follow(self.config.drone, self.config.dt_s, view.pose, center, velocity, tau)
            plan = replace(base, command=command)
        here = view.pose.xy()
        gate = self.params.follow_gate * max(r, 1.0)
        self._holding_view = self._holding_view or self._committed or uncertainty <= gate
        if self._holding_view:
            z = self._camera_altitude(snap, points, here)
        else:
            # Gather readings at the navigation altitude, where they carry the most
            # horizontal information, until the fixes are good enough to hold in view
            # from a footprint little wider than the circle.
            z = self.config.drone.altitude_m
        confident = self._confidence(snap, points, here, view.pose.z)
        return replace(plan, altitude_m=z, confidence=confident)

    def _camera_altitude(self, snap: Snapshot, points: np.ndarray, here: Point) -> float:
        """While following: the altitude whose footprint holds every target's region
        (the navigation altitude until every target is placed), climbing at once when
        more is needed and descending only past ``descend_hold_m`` (no pumping)."""
        drone = self.config.drone
        need = float(self._follow_reach(snap, points, here).max()) + self.params.cover_floor_m
        target = min(self.config.altitude_for(need), drone.z_max_m)
        held = self._held_z
        if held is None or target > held or target < held - self.params.descend_hold_m:
            held = target
        self._held_z = held
        return held

    def _follow_reach(self, snap: Snapshot, points: np.ndarray, here: Point) -> np.ndarray:
        """Per target, the camera's reach from ``here`` while following
        (:func:`radial_reach`; without a fit, at its measured range: :func:`reach`)."""
        extra = self._walked(snap)[1]
        fit_reach = radial_reach(points, snap.cov, here, self.params.follow_sigmas, extra)
        return np.where(np.isfinite(fit_reach), fit_reach, self._reach(snap, points, here))

    def _walked(self, snap: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        """:func:`walked_on` since the group's state last changed."""
        age = max(snap.t_s - (self._start_s if self._start_s is not None else snap.t_s), 0.0)
        prior = self._tracker.config.motion.speed_prior_mps
        return walked_on(snap, age, self.params.walk_floor_mps, prior)

    def _center_velocity(self, snap: Snapshot, points: np.ndarray, center: Point) -> Point:
        """Velocity of the Welzl centre: the centre of the estimates one second on."""
        ahead = self._ahead(points + snap.velocities * snap.trusted[:, None])
        return (ahead.x - center[0], ahead.y - center[1])

    def rings(self, need_m: float) -> list[float]:
        """The cruising rings over a circle of radius ``need_m`` (:meth:`Cruise.rings`)."""
        return self._cruise.rings(need_m)

    def revisit_s(self, need_m: float, drift_mps: float = 0.0) -> float:
        """The cruising revisit time (:meth:`Cruise.revisit_s`)."""
        return self._cruise.revisit_s(need_m, drift_mps)

    # -- steering ------------------------------------------------------------------

    def _goto(self, pose: Pose, target: Point) -> VehicleCommand:
        return goto(self.config.drone, self.config.dt_s, pose, target)

    def _orbit(
        self, pose: Pose, center: Point, radius: float, drift: Point = (0.0, 0.0)
    ) -> VehicleCommand:
        return orbit(self.config.drone, self.config.dt_s, pose, center, radius, drift)
