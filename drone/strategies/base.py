"""The strategy interface: what a navigation strategy sees and what it answers.

Every control step the core hands a strategy a :class:`View` — the drone's own pose,
every beacon's filtered (d, ḋ) sorted farthest first, and a :class:`Locator` it may ask
for position estimates of any beacon (computed on demand, so a strategy that needs
five pays for five and one that needs all pays for all) — and gets a :class:`Plan`:
the vehicle command, the target it pursues, and whether it has reached its goal
(``converged``, with the altitude it wants for the vertical phase).

A strategy never sees true positions: it is built from a :class:`StrategyConfig`
(the drone's limits and the navigation parameters — no beacon list), and its inputs
are ranges, its own pose and time. The vertical phase, holding, landing and aborting
belong to :class:`drone.core.DroneCore`, so a new strategy only decides where to go
(and, through :meth:`Strategy.make_tracker`, which localizer the core feeds for it).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

from drone.localization import Localizer
from drone.ranging import Range, RangeTable
from drone.vehicle import Pose, VehicleCommand
from shared.geometry import Point
from shared.scenario import DroneConfig, NavigationConfig, RadioConfig, Scenario


@dataclass(frozen=True)
class StrategyConfig:
    """What a strategy may know before the mission: limits and parameters, no targets."""

    drone: DroneConfig
    navigation: NavigationConfig
    radio: RadioConfig
    """The drone's own radio model (eq. 4 parameters), to invert RSSI."""
    dt_s: float
    mobile: bool
    """The group is declared mobile: follow it, never stop (the paper's mobile variant)."""
    position_tol_m: float = 0.0
    """The vehicle's horizontal position-hold error (m): a goal position within it counts
    as reached (0: the unicycle, which flies exactly to a point)."""
    position_sd_m: float = 0.0
    """The error of the vehicle's reported horizontal position (m; 0: exact)."""

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, position_tol_m: float = 0.0, position_sd_m: float = 0.0
    ) -> StrategyConfig:
        return cls(
            drone=scenario.drone,
            navigation=scenario.navigation,
            radio=scenario.radio,
            dt_s=scenario.mission.dt_s,
            mobile=declared_mobile(scenario),
            position_tol_m=position_tol_m,
            position_sd_m=position_sd_m,
        )

    @property
    def max_footprint_m(self) -> float:
        """Radius of the camera footprint at z_max (eq. 2): the widest the drone sees."""
        return self.drone.z_max_m * math.tan(0.5 * self.drone.camera_fov_rad)

    def altitude_for(self, radius_m: float) -> float:
        """Eq. (2) solved for z (r = z·tan(φ/2)), clamped to [z_min, z_max]."""
        z = radius_m / math.tan(0.5 * self.drone.camera_fov_rad)
        return min(max(z, self.drone.z_min_m), self.drone.z_max_m)


def declared_mobile(scenario: Scenario) -> bool:
    """Whether the mission declares a moving group.

    The rule is the mission's declaration, not a measurement: a scenario whose
    ``[targets] speed_range`` reaches above 0 (and whose ``schedule``, if any, walks at
    some point) or whose ``[[beacon]] velocity`` or ``segments`` move declares a mobile
    group (in the field, the operator's mission file says so). Only
    this one boolean is read from the target part of the scenario; positions never.
    """
    targets = scenario.targets
    if (
        targets is not None
        and targets.speed_range[1] > 0.0
        and (not targets.schedule or any(f > 0.0 for f, _ in targets.schedule))
    ):
        return True
    return any(
        b.velocity != (0.0, 0.0) or any(s.velocity != (0.0, 0.0) for s in b.segments)
        for b in scenario.explicit_beacons
    )


class Locator(Protocol):
    """Position estimates on demand (see :class:`drone.localization.Localizer`)."""

    def estimate(self, beacon: str) -> Point | None: ...

    def estimates(self, beacons: Iterable[str]) -> Mapping[str, Point | None]: ...


class Tracker(Locator, Protocol):
    """What the core feeds: a :class:`Locator` that learns from the readings (every
    accepted RSSI sample, as it arrives) and from the filtered ranges (every step)."""

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> None: ...

    def add(self, pose: Pose, ranges: Mapping[str, Range], t_s: float = 0.0) -> None: ...

    def forget(self, beacon: str) -> None: ...


@dataclass(frozen=True)
class View:
    """One control step as a strategy sees it."""

    t_s: float
    pose: Pose
    ranges: Sequence[tuple[str, Range]]
    """Every beacon heard, farthest first (ties by id); built on demand, item by item
    (:class:`drone.ranging.SortedRanges`), so a strategy that reads the first pays for
    one."""
    locator: Locator
    table: RangeTable | None = None
    """The same ranges as arrays (the core's :class:`drone.ranging.RangeTable`), for a
    strategy that works on every beacon at once; None when built by hand."""


@dataclass(frozen=True)
class Belief:
    """How sure a strategy's tracker is of one beacon."""

    covariance: tuple[float, float, float]
    """Of the position estimate (m²): σₓₓ, σₓᵧ, σᵧᵧ."""
    tx_offset_db: float | None = None
    """The beacon's p_t minus the nominal one, as estimated (dB), and its deviation."""
    tx_offset_sd_db: float | None = None


@dataclass(frozen=True)
class Plan:
    """A strategy's answer for one step."""

    command: VehicleCommand
    farthest: str | None = None
    converged: bool = False
    """The goal position is reached: the core stops and starts the vertical phase."""
    altitude_m: float | None = None
    """The altitude the vertical phase should reach (when ``converged``); otherwise,
    when set, the altitude to hold while flying ``command`` (the core climbs or descends
    toward it at the same time)."""
    center: Point | None = None
    radius_m: float | None = None
    estimates: Mapping[str, Point | None] = field(default_factory=dict)
    """The position estimates the strategy used this step (published by the core)."""
    cruising: bool = False
    """The group is too spread for the camera at z_max: the core climbs to
    ``altitude_m`` (z_max) and then flies ``command``, an orbit (the paper's cruising
    mode), in mode CRUISING."""
    revisit_s: float | None = None
    """While cruising: every target is in the camera's footprint at least once this often."""
    beliefs: Mapping[str, Belief] = field(default_factory=dict)
    """The uncertainty of ``estimates``, by beacon (where the tracker states one)."""
    confidence: float | None = None
    """The strategy's probability that every target is in the footprint at the altitude
    it asks for (None when it cannot say)."""


class Strategy(ABC):
    """A navigation strategy. Subclasses set ``name`` and implement :meth:`plan`."""

    name: ClassVar[str]
    summary: ClassVar[str] = ""

    def __init__(self, config: StrategyConfig) -> None:
        self.config = config

    def make_tracker(self) -> Tracker:
        """The localizer the core feeds for this strategy (static least squares here;
        a strategy for moving groups may return one with a motion model)."""
        return Localizer()

    @abstractmethod
    def plan(self, view: View) -> Plan:
        """The command for this step."""

    @property
    def moving(self) -> bool:
        """The group walks: follow it, never stop (the declaration, unless the strategy's
        tracker finds otherwise from the readings)."""
        return self.config.mobile

    def motion_states(self) -> Mapping[str, bool]:
        """Each beacon's motion state as the strategy knows it (True: it walks); empty
        when it does not tell them apart."""
        return {}

    def confidence_now(self, pose: Pose) -> float | None:
        """The probability that every target is in the footprint of ``pose`` now, for
        the steps the core does not plan (ascending, hovering); None: not claimed."""
        return None
