"""The drone's pure core: RSSI samples and its own pose in, vehicle commands out.

    observe(beacon, rssi, t) ─► queued (RangeBank, and the strategy's tracker)
    step(t, pose) ─► RangeBank (d, ḋ per beacon, batched) ─► tracker.add
                  ─► Strategy.plan ─► mode machine ─► Decision

Modes (a small state machine; commands arrive through :meth:`DroneCore.command`):

    IDLE ──start──► NAVIGATING ──converged──► ASCENDING ──at altitude──► HOVERING
         └─(moving)─► FOLLOWING (never stops)
    NAVIGATING ◄──the group walks / stands──► FOLLOWING
    ASCENDING / HOVERING ──the group walks again──► FOLLOWING
    NAVIGATING / FOLLOWING ◄──too spread / coverable again──► CRUISING
    NAVIGATING / FOLLOWING / CRUISING / ASCENDING / HOVERING ──hold──► HOLDING ──resume──► back
    any but LANDED / ABORTED ──land──► LANDING (down at w̄ to z_min) ──► LANDED
    any ──abort──► ABORTED (everything stops at once)

CRUISING is the paper's cruising mode: the strategy finds the group too spread for the
camera to cover at z_max (its smallest circle wider than the footprint), so the core
climbs to z_max and flies the strategy's orbit, which brings every target into view at
least once per ``Decision.revisit_s``; the strategy keeps estimating, and once the
group fits the footprint again the core returns to NAVIGATING (FOLLOWING) and to the
navigation altitude, vertically first.

The core never raises on input: a sample or a pose that is not finite or out of range,
or a sample stamped more than :data:`~drone.pose_trail.TRAIL_S` before the newest step
(``rssi/late``), is dropped and counted by reason in :attr:`DroneCore.dropped`. Its only
inputs are (beacon id, RSSI, time), its own pose and the mission's configuration; from the
target part of the scenario it reads nothing but the declaration that the group is
mobile, and that only as the strategy's prior: whether the group walks is the strategy's
(:attr:`Strategy.moving`), decided from the readings where its tracker can.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from functools import cached_property

from drone.localization import Point
from drone.pose_trail import PoseTrail
from drone.ranging import RangeBank, RangeFilterConfig, RangeTable
from drone.strategies import make_strategy
from drone.strategies.base import Belief, Plan, View
from drone.vehicle import STOP, Pose, VehicleCommand
from shared.messages import BeaconEstimate
from shared.radio import RSSI_MAX_DBM, RSSI_MIN_DBM, RadioModel
from shared.scenario import Scenario

COORD_MAX_M = 1e7
_VAR_MAX = 1e14
"""Covariances are clamped to the bounds of BeaconEstimate.covariance (m²)."""
ALTITUDE_TOL_M = 1e-6
SETTLE_S = 1.0
"""A vehicle with a position tolerance is settled at the strategy's stop once it has
stayed within that tolerance of it this long: braking from v̄ it flies past the stop and
back (ArduCopter SITL: 0.12-0.26 m past, about 0.5 s after the stop), through the
tolerance in a tick or two."""
SETTLE_MAX_S = 10.0
"""A vehicle not settled this long after the stop (a steady wind, a biased position
hold) counts as settled all the same."""
_ID = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
COMMANDS = ("start", "hold", "resume", "land", "abort")
_T_MAX = 1.7e308
_VALID_IDS_MAX = 100_000


class Mode(StrEnum):
    IDLE = "IDLE"
    NAVIGATING = "NAVIGATING"
    ASCENDING = "ASCENDING"
    HOVERING = "HOVERING"
    FOLLOWING = "FOLLOWING"
    CRUISING = "CRUISING"
    HOLDING = "HOLDING"
    LANDING = "LANDING"
    LANDED = "LANDED"
    ABORTED = "ABORTED"


_FLYING = (Mode.NAVIGATING, Mode.FOLLOWING, Mode.CRUISING, Mode.ASCENDING, Mode.HOVERING)
_PLANNING = (Mode.NAVIGATING, Mode.FOLLOWING, Mode.CRUISING)


@dataclass(frozen=True)
class Decision:
    """The outcome of one control step."""

    command: VehicleCommand
    mode: Mode
    farthest: str | None
    max_range_m: float | None
    center: Point | None
    radius_m: float | None
    goal_reached: bool
    stopped: bool = False
    """The strategy has stopped the horizontal motion (converged) at some step."""
    revisit_s: float | None = None
    """In CRUISING: every target is seen at least once this often (s)."""
    ranges: RangeTable | None = field(default=None, repr=False, compare=False)
    """Every beacon's filtered range this step (arrays; see :class:`RangeTable`)."""
    positions: Mapping[str, Point | None] = field(default_factory=dict, repr=False, compare=False)
    """The position estimates the strategy used this step."""
    beliefs: Mapping[str, Belief] = field(default_factory=dict, repr=False, compare=False)
    """Their uncertainty, by beacon."""
    confidence: float | None = None
    """The strategy's probability that every target is in the footprint (see Plan)."""
    motion: Mapping[str, bool] = field(default_factory=dict, repr=False, compare=False)
    """Each beacon's motion state (True: it walks), where the strategy tells."""

    @cached_property
    def estimates(self) -> tuple[BeaconEstimate, ...]:
        """One :class:`BeaconEstimate` per beacon heard, in the order first heard —
        built when first asked for (a step that nobody publishes does not pay for it)."""
        table = self.ranges
        if table is None:
            return ()
        return tuple(
            _estimate(b, d, rate, self.positions.get(b), self.beliefs.get(b), self.motion.get(b))
            for b, d, rate in zip(table.ids, table.d.tolist(), table.rate.tolist(), strict=True)
        )


class DroneCore:
    """Range filter, localisation, strategy and mode machine of one drone."""

    def __init__(
        self,
        scenario: Scenario,
        strategy: str | None = None,
        altitude_tol_m: float = ALTITUDE_TOL_M,
        cover_margin_m: float = 0.0,
        position_tol_m: float = 0.0,
        position_sd_m: float = 0.0,
    ) -> None:
        """``altitude_tol_m``: how close to a goal altitude counts as there (a real
        vehicle's altitude never settles to the micrometre of the unicycle's);
        ``cover_margin_m``: climbed above the strategy's final altitude (a real vehicle's
        position error, which the footprint must absorb); ``position_tol_m``: how close
        to a goal position counts as there, for the strategy (a real vehicle's
        position-hold error; 0: the strategy's own tolerance alone); ``position_sd_m``:
        the error of the vehicle's reported position (0: exact)."""
        key = "strategy" if strategy is not None else "[drone] strategy"
        name = strategy or scenario.drone.strategy
        self._strategy = make_strategy(name, scenario, key, position_tol_m, position_sd_m)
        self.strategy_name = self._strategy.name
        self._drone = scenario.drone
        self._dt = scenario.mission.dt_s
        self._mobile = self._strategy.moving
        self._bank = RangeBank(
            RadioModel.from_config(scenario.radio),
            RangeFilterConfig.for_drone(scenario.drone),
            scenario.drone.max_beacons,
        )
        self._locator = self._strategy.make_tracker()
        self._altitude_tol_m = altitude_tol_m
        self._position_tol_m = position_tol_m
        self._stop: tuple[float, Point] | None = None
        """When and where the strategy stopped the drone (its goal position)."""
        self._near_since: float | None = None
        """Since when the drone has stayed within ``position_tol_m`` of that stop."""
        self._cover_margin_m = cover_margin_m
        self._altitude = scenario.drone.altitude_m
        self._nav_altitude = scenario.drone.altitude_m
        self._restore_altitude = False
        self._mode = Mode.IDLE
        self._resume_to = Mode.IDLE
        self._goal_altitude: float | None = None
        self._last_plan = Plan(command=STOP)
        self._stopped = False
        self._last_t = -math.inf
        self._trail = PoseTrail()
        self.dropped: Counter[str] = Counter()
        self._valid_ids: set[str] = set()
        """Ids already checked against the id pattern (bounded)."""

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def mobile(self) -> bool:
        """The group has walked at some step (or was declared to)."""
        return self._mobile

    @property
    def moving(self) -> bool:
        """The strategy's state of the group now: it walks."""
        return self._strategy.moving

    # -- inputs -------------------------------------------------------------------

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> bool:
        """Queue one RSSI sample (folded in at the next step); False if dropped (counted)."""
        # The common case first, cheaply: a known id, float values plainly in range.
        if not (
            type(rssi_dbm) is float
            and type(t_s) is float
            and RSSI_MIN_DBM <= rssi_dbm <= RSSI_MAX_DBM
            and 0.0 <= t_s <= _T_MAX
            and beacon in self._valid_ids
        ):
            reason = self._check_sample(beacon, rssi_dbm, t_s)
            if reason is not None:
                self.dropped[reason] += 1
                return False
            if len(self._valid_ids) < _VALID_IDS_MAX:
                self._valid_ids.add(beacon)
            rssi_dbm, t_s = float(rssi_dbm), float(t_s)
        # Taken before the newest step (a stalled link): at the altitude it was taken at.
        altitude = self._altitude if t_s >= self._last_t else self._trail.altitude_at(t_s)
        if altitude is None:
            self.dropped["rssi/late"] += 1
            return False
        reason = self._bank.observe(beacon, rssi_dbm, t_s, altitude)
        if reason is not None:
            self.dropped[reason] += 1
            return False
        self._locator.observe(beacon, rssi_dbm, t_s)
        return True

    @staticmethod
    def _check_sample(beacon: object, rssi_dbm: object, t_s: object) -> str | None:
        if not isinstance(beacon, str) or not _ID.match(beacon):
            return "rssi/id"
        rssi = _number(rssi_dbm)
        if not math.isfinite(rssi):
            return "rssi/nonfinite"
        if not RSSI_MIN_DBM <= rssi <= RSSI_MAX_DBM:
            return "rssi/range"
        t = _number(t_s)
        if not (math.isfinite(t) and t >= 0.0):
            return "rssi/time"
        return None

    def forget(self, beacon: str) -> None:
        """Stop using ``beacon`` (its liveliness was lost); a new sample brings it back."""
        self._bank.forget(beacon)
        self._locator.forget(beacon)

    def command(self, name: str) -> tuple[bool, Mode, str | None]:
        """Apply an operator command; (accepted, mode afterwards, error or None)."""
        mode = self._mode
        if name == "abort":
            self._mode = Mode.ABORTED
        elif name == "start":
            if mode in _PLANNING:
                return (True, mode, None)
            if mode != Mode.IDLE:
                return (False, mode, f"cannot start in mode {mode}")
            self._mode = Mode.FOLLOWING if self._strategy.moving else Mode.NAVIGATING
        elif name == "hold":
            if mode == Mode.HOLDING:
                return (True, mode, None)
            if mode not in _FLYING:
                return (False, mode, f"cannot hold in mode {mode}")
            self._resume_to, self._mode = mode, Mode.HOLDING
        elif name == "resume":
            if mode != Mode.HOLDING:
                return (False, mode, f"cannot resume in mode {mode}: not holding")
            self._mode = self._resume_to
        elif name == "land":
            if mode in (Mode.LANDED, Mode.ABORTED):
                return (False, mode, f"cannot land in mode {mode}")
            self._mode = Mode.LANDING
        else:
            known = ", ".join(COMMANDS)
            return (False, mode, f"unknown command {name!r}; known: {known}")
        return (True, self._mode, None)

    # -- the control step ----------------------------------------------------------

    def step(self, t_s: float, pose: Pose) -> Decision:
        """One control step at time ``t_s`` with the drone at ``pose``."""
        if not _valid_pose(pose) or not math.isfinite(_number(t_s)):
            self.dropped["step/invalid"] += 1
            return self._decision(STOP, None, self._last_plan)
        if t_s < self._last_t:
            self.dropped["step/stale"] += 1
            return self._decision(STOP, None, self._last_plan)
        self._last_t = t_s
        self._altitude = pose.z
        self._trail.append(t_s, (pose.x, pose.y, pose.z))
        ranges = self._bank.ranges(t_s)
        self._locator.add(pose, ranges, t_s)
        command = STOP
        self._follow_motion()
        mode = self._mode
        if mode in _PLANNING:
            plan = self._strategy.plan(View(t_s, pose, ranges.sorted(), self._locator, ranges))
            self._last_plan = plan
            command = self._planned(plan, pose)
            mode = self._mode
            if plan.converged and not self._strategy.moving and mode != Mode.CRUISING:
                self._stopped = True
                self._stop = (t_s, pose.xy())
                self._near_since = t_s
                goal = plan.altitude_m if plan.altitude_m is not None else pose.z
                self._goal_altitude = min(goal + self._cover_margin_m, self._drone.z_max_m)
                self._mode = Mode.ASCENDING
                mode = self._mode
        if mode == Mode.ASCENDING:
            goal = self._goal_altitude if self._goal_altitude is not None else pose.z
            command = self._vertical(pose.z, goal)
            if command.w == 0.0 and self._settled(t_s, pose):
                self._mode = Mode.HOVERING
        elif mode == Mode.LANDING:
            command = self._vertical(pose.z, self._drone.z_min_m)
            # Below z_min is landed too: an autopilot's own LAND descends through it in a
            # tick or two (the unicycle stops at z_min).
            if command.w == 0.0 or pose.z < self._drone.z_min_m:
                command = STOP
                self._mode = Mode.LANDED
        plan = self._last_plan
        if mode not in _PLANNING:
            # a claim about the footprint only while there is one in the air
            airborne = mode not in (Mode.IDLE, Mode.LANDED, Mode.ABORTED)
            now = self._strategy.confidence_now(pose) if airborne else None
            plan = replace(plan, confidence=now)
        return self._decision(command, ranges, plan)

    def _follow_motion(self) -> None:
        """The mode that fits the group's state: FOLLOWING while it walks (from
        NAVIGATING, or from ASCENDING / HOVERING when a group that stood walks on),
        NAVIGATING once it stands (the strategy then converges over it anew)."""
        moving = self._strategy.moving
        self._mobile = self._mobile or moving
        mode = self._mode
        if moving and mode in (Mode.NAVIGATING, Mode.ASCENDING, Mode.HOVERING):
            self._mode = Mode.FOLLOWING
        elif not moving and mode == Mode.FOLLOWING:
            self._mode = Mode.NAVIGATING

    def _planned(self, plan: Plan, pose: Pose) -> VehicleCommand:
        """The command for a plan in NAVIGATING / FOLLOWING / CRUISING: enter or leave
        CRUISING as the plan says, and change altitude (vertically, alone) first."""
        if plan.cruising:
            self._mode = Mode.CRUISING
            goal = plan.altitude_m if plan.altitude_m is not None else self._drone.z_max_m
            climb = self._vertical(pose.z, goal)
            return climb if climb.w != 0.0 else plan.command
        if self._mode == Mode.CRUISING:
            self._mode = Mode.FOLLOWING if self._strategy.moving else Mode.NAVIGATING
            self._restore_altitude = plan.altitude_m is None
        if plan.altitude_m is not None and not plan.converged:
            # The strategy holds an altitude while it flies (its coverage): climb or
            # descend toward it at the same time.
            self._restore_altitude = False
            w = self._vertical(pose.z, plan.altitude_m).w
            return VehicleCommand(plan.command.u, plan.command.v, w)
        if self._restore_altitude:
            back = self._vertical(pose.z, self._nav_altitude)
            if back.w != 0.0:
                return back
            self._restore_altitude = False
        return plan.command

    def _settled(self, t_s: float, pose: Pose) -> bool:
        """Whether the drone has stayed within ``position_tol_m`` of where the strategy
        stopped it for ``SETTLE_S`` (or ``SETTLE_MAX_S`` has passed since the stop): a
        real vehicle brakes past that point and comes back; the unicycle stops on it (no
        tolerance: at once)."""
        if self._position_tol_m <= 0.0 or self._stop is None:
            return True
        stopped_at, where = self._stop
        if math.dist(pose.xy(), where) > self._position_tol_m:
            self._near_since = None
        elif self._near_since is None:
            self._near_since = t_s
        near = self._near_since is not None and t_s - self._near_since >= SETTLE_S - 1e-9
        return near or t_s - stopped_at >= SETTLE_MAX_S - 1e-9

    def _vertical(self, z: float, goal: float) -> VehicleCommand:
        """w that reaches ``goal`` at w̄ without overshooting within one period."""
        gap = goal - z
        if abs(gap) <= self._altitude_tol_m:
            return STOP
        w = max(-self._drone.w_max, min(self._drone.w_max, gap / self._dt))
        return VehicleCommand(0.0, 0.0, w)

    def _decision(self, command: VehicleCommand, ranges: RangeTable | None, plan: Plan) -> Decision:
        farthest: str | None = None
        max_range: float | None = None
        row = ranges.farthest_row() if ranges is not None else None
        if ranges is not None and row is not None:
            farthest = ranges.ids[row]
            max_range = float(ranges.d[row])
        return Decision(
            command=command,
            mode=self._mode,
            farthest=farthest,
            max_range_m=max_range,
            ranges=ranges,
            positions=plan.estimates,
            beliefs=plan.beliefs,
            confidence=plan.confidence,
            center=plan.center,
            radius_m=plan.radius_m,
            goal_reached=self._mode == Mode.HOVERING,
            stopped=self._stopped,
            revisit_s=plan.revisit_s if self._mode == Mode.CRUISING else None,
            motion=self._strategy.motion_states(),
        )


def _estimate(
    beacon: str,
    d: float,
    rate: float,
    position: Point | None,
    belief: Belief | None,
    moving: bool | None = None,
) -> BeaconEstimate:
    if belief is None:
        return BeaconEstimate(
            beacon=beacon,
            range_m=min(d, COORD_MAX_M),
            range_rate_mps=rate,
            position=position,
            moving=moving,
        )
    cov = tuple(max(-_VAR_MAX, min(_VAR_MAX, c)) for c in belief.covariance)
    return BeaconEstimate(
        beacon=beacon,
        range_m=min(d, COORD_MAX_M),
        range_rate_mps=rate,
        position=position,
        covariance=(cov[0], cov[1], cov[2]) if all(math.isfinite(c) for c in cov) else None,
        tx_offset_db=belief.tx_offset_db,
        tx_offset_sd_db=belief.tx_offset_sd_db,
        moving=moving,
    )


def _number(value: object) -> float:
    """``value`` as a float, or NaN if it is not a real number (bools are not)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)


def _valid_pose(pose: object) -> bool:
    if not isinstance(pose, Pose):
        return False
    values = (pose.x, pose.y, pose.z, pose.heading)
    return all(abs(_number(v)) <= COORD_MAX_M for v in values)
