"""The scenario file (TOML, docs/interfaces.md) loaded into typed, frozen configuration.

``load_scenario(path)`` reads the file, checks every value against its rule and returns a
:class:`Scenario`; anything wrong raises :class:`ScenarioError` naming the file, the key,
the value and the rule. Each table of the file is a :class:`shared.rules.Section`: its
fields' types and constraints are the rules. Random targets (``[targets]``) are drawn
here, from the mission seed, so every program that loads the same file with the same seed
sees the same group.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, ClassVar

import msgspec
import numpy as np
from msgspec import Meta

from shared.errors import MISSING, ScenarioError
from shared.geometry import in_polygon
from shared.keys import NAME_PATTERN
from shared.rules import Broken, Section, Vec2, above, at_least, convert, vector, within
from shared.vehicle_config import VehicleConfig, parse_vehicle

Name = Annotated[
    str,
    Meta(
        min_length=1, pattern=NAME_PATTERN, description="must be 1-64 letters, digits, '_' or '-'"
    ),
]
Text = Annotated[str, Meta(min_length=1)]


class MissionConfig(Section, frozen=True):
    name: Name = "mission"
    duration_s: Annotated[float, above(0)] = 120.0
    seed: Annotated[int, at_least(0)] = 1
    dt_s: Annotated[float, within("(0, 10]")] = 0.1


AFTER_STOP = ("gather", "cover")
"""``[drone] after_stop``: the pursuit strategy's plan over a group found standing."""


class DroneConfig(Section, frozen=True):
    id: Name = "d1"
    start: Vec2 = (0.0, 0.0)
    heading_rad: float = 3.0 * math.pi / 2.0
    altitude_m: float = 5.0
    """Within [z_min_m, z_max_m]."""
    z_min_m: Annotated[float, at_least(0)] = 2.0
    z_max_m: Annotated[float, above(0)] = 30.0
    camera_fov_rad: Annotated[float, Meta(gt=0, lt=math.pi, description="must be in (0, π)")] = (
        math.pi / 2.0
    )
    v_max: Annotated[float, above(0)] = 0.5
    u_max: Annotated[float, above(0)] = 1.0
    w_max: Annotated[float, above(0)] = 1.0
    strategy: Text = "pursuit"
    max_beacons: Annotated[int, at_least(2)] = 2000
    """The largest group the drone accepts; beacons past it are dropped and counted."""
    after_stop: Text = "gather"
    """What the pursuit strategy does over a group found standing after it walked, until
    its fixes are certain: ``gather`` readings low (the group may leave the footprint;
    a walk resumed is told sooner) or ``cover`` every target's region from the altitude
    that holds them all."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.after_stop not in AFTER_STOP:
            raise Broken(("after_stop",), f"must be one of {', '.join(AFTER_STOP)}")
        low, high = self.z_min_m, self.z_max_m
        if low > high:
            raise Broken(("z_min_m",), f"must be <= z_max_m ({high})", low, raw=False)
        if not low <= self.altitude_m <= high:
            rule = f"must be within [z_min_m, z_max_m] = [{low}, {high}]"
            raise Broken(("altitude_m",), rule, self.altitude_m)


class RadioConfig(Section, frozen=True):
    """``[radio]``: the nominal model of eq. (4) (what the drone is told: ``tx_power_dbm``,
    ``path_loss_exponent``, ``shadowing_sigma_db``, ``rate_hz``) and the simulated channel
    beyond it (what only the simulated beacons use, :mod:`shared.channel`). ``preset``
    names a set of channel values; keys given beside it override them."""

    infinite: ClassVar[frozenset[str]] = frozenset({"fading_k_db"})

    tx_power_dbm: Annotated[float, within("[-150, 50]")] = -40.0
    path_loss_exponent: Annotated[float, within("(0, 10]")] = 2.0
    shadowing_sigma_db: Annotated[float, within("[0, 30]")] = 0.0
    rate_hz: Annotated[float, within("(0, 1000]")] = 10.0
    preset: Text = "paper"
    tx_offset_db: Annotated[float, within("[0, 30]")] = 0.0
    """Each beacon's true p_t is drawn uniformly within ± this of ``tx_power_dbm``."""
    path_loss_exponent_spread: Annotated[
        float, Meta(ge=0, description="must be >= 0 and below path_loss_exponent")
    ] = 0.0
    """Each beacon's true ε is drawn uniformly within ± this of ``path_loss_exponent``."""
    shadowing_decorrelation_m: Annotated[float, within("[0, 10000]")] = 0.0
    """0: i.i.d. shadowing per reading (the paper); > 0: a spatial field over the drone's
    position with correlation exp(−d / this) (Gudmundson)."""
    fading_k_db: Annotated[float, Meta(ge=-30, description="must be in [-30, 60] or inf")] = (
        math.inf
    )
    """Rician K factor of fast fading, independent per reading; inf: no fading."""
    quantization_db: Annotated[float, within("[0, 10]")] = 0.0
    """Readings are rounded to multiples of this (1.0: integer dBm); 0: not rounded."""
    loss_rate: Annotated[float, within("[0, 1)")] = 0.0
    """Probability that a reading is lost."""
    sensitivity_dbm: Annotated[float, within("[-200, 50]")] = -200.0
    """Readings below this are not heard."""

    def __post_init__(self) -> None:
        if self.preset not in RADIO_PRESETS:
            raise Broken(("preset",), f"must be one of {', '.join(RADIO_PRESETS)}")
        super().__post_init__()
        if not (self.fading_k_db <= 60 or self.fading_k_db == math.inf):
            raise Broken(("fading_k_db",), "must be in [-30, 60] or inf")
        if not self.path_loss_exponent_spread < self.path_loss_exponent:
            rule = "must be >= 0 and below path_loss_exponent"
            raise Broken(("path_loss_exponent_spread",), rule, self.path_loss_exponent_spread)


RADIO_PRESETS: dict[str, dict[str, float]] = {
    "paper": {},
    "field": {
        "tx_offset_db": 3.0,
        "path_loss_exponent_spread": 0.3,
        "shadowing_sigma_db": 3.0,
        "shadowing_decorrelation_m": 5.0,
        "fading_k_db": 6.0,
        "quantization_db": 1.0,
        "loss_rate": 0.1,
        "sensitivity_dbm": -95.0,
    },
}
"""``[radio] preset``: channel values that the keys of ``[radio]`` override."""


class NavigationConfig(Section, frozen=True):
    """Parameters of the navigation law (6) and of Algorithm 1 (the paper's Table 2)."""

    d0_m: Annotated[float, at_least(0)] = 1.0
    gamma: Annotated[float, above(0)] = 1.0
    delta: Annotated[float, above(0)] = 0.1
    k_estimates: Annotated[int, at_least(2)] = 5
    stop_threshold_m: Annotated[float, above(0)] = 0.2


class Segment(Section, frozen=True):
    """A leg of a beacon's walk: ``{velocity = [vx, vy], duration_s = T}``."""

    shape: ClassVar[str] = "each must be {velocity = [vx, vy], duration_s}"

    velocity: Vec2
    duration_s: Annotated[float, above(0)]


class BeaconSpec(Section, frozen=True):
    id: Name
    position: Vec2
    velocity: Vec2 = (0.0, 0.0)
    segments: Annotated[
        tuple[Segment, ...], Meta(description="must be an array of {velocity, duration_s}")
    ] = ()
    """Piecewise motion from ``position`` at t = 0, in order; after the last the target
    stays where it is. Exclusive with a nonzero ``velocity``."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.segments and self.velocity != (0.0, 0.0):
            raise Broken(("segments",), "cannot go with a velocity")


class TargetsSpec(Section, frozen=True):
    count: Annotated[int, at_least(1)]
    area: Annotated[tuple[float, float, float, float], vector(4)] = (0.0, 0.0, 10.0, 10.0)
    speed_range: Vec2 = (0.0, 0.0)
    direction_rad: float = 0.0
    schedule: Annotated[
        tuple[Vec2, ...], Meta(description="must be an array of [speed_factor, duration_s]")
    ] = ()
    """The group walks, stops and walks on: (speed factor, duration_s) in order, each
    target's drawn velocity times the factor; after the last span the group stays."""

    def __post_init__(self) -> None:
        super().__post_init__()
        x0, y0, x1, y1 = self.area
        if not (x0 < x1 and y0 < y1):
            rule = "must be [xmin, ymin, xmax, ymax] with xmin < xmax, ymin < ymax"
            raise Broken(("area",), rule)
        low, high = self.speed_range
        if not 0 <= low <= high:
            rule = "must be [lo, hi] with 0 <= lo <= hi"
            raise Broken(("speed_range",), rule, list(self.speed_range), raw=False)
        for i, (factor, duration) in enumerate(self.schedule):
            if factor < 0 or duration <= 0:
                raise Broken(("schedule", i), "needs speed_factor >= 0 and duration_s > 0")


class GeofenceConfig(Section, frozen=True):
    """``[geofence]``: a circle ``[x, y, r]`` or a polygon ``[[x, y], …]`` (one of them)
    that the drone never leaves (drone.safety)."""

    circle: Annotated[tuple[float, float, float], vector(3)] | None = None
    polygon: (
        Annotated[
            tuple[Vec2, ...], Meta(min_length=3, description="must be an array of >= 3 [x, y]")
        ]
        | None
    ) = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.circle is None) == (self.polygon is None):
            raise Broken((), "needs exactly one of circle or polygon")
        if self.circle is not None and not self.circle[2] > 0:
            raise Broken(("circle",), "radius must be > 0")
        vs = self.polygon or ()
        twice_area = sum(
            a[0] * b[1] - b[0] * a[1] for a, b in zip(vs, vs[1:] + vs[:1], strict=True)
        )
        if vs and abs(twice_area) <= 1e-9:
            raise Broken(("polygon",), "must enclose an area")

    def contains(self, x: float, y: float) -> bool:
        """True when (x, y) is inside the fence or on its boundary."""
        if self.circle is not None:
            cx, cy, r = self.circle
            return math.hypot(x - cx, y - cy) <= r
        return in_polygon(self.polygon or (), x, y)


class SafetyConfig(Section, frozen=True):
    """``[safety]``: no horizontal motion while the newest RSSI is older than this."""

    stale_limit_s: Annotated[float, above(0)] = 1.0


def _default(kind: type[Section]) -> Any:
    return msgspec.field(default_factory=kind)


class _File(Section, frozen=True):
    """The whole file, and the rules across its tables."""

    mission: MissionConfig = _default(MissionConfig)
    drone: DroneConfig = _default(DroneConfig)
    radio: RadioConfig = _default(RadioConfig)
    navigation: NavigationConfig = _default(NavigationConfig)
    beacon: Annotated[tuple[BeaconSpec, ...], Meta(description="must be an array of tables")] = ()
    targets: TargetsSpec | None = None
    geofence: GeofenceConfig | None = None
    safety: SafetyConfig = _default(SafetyConfig)
    vehicle: Any = None
    """Checked by :func:`shared.vehicle_config.parse_vehicle`."""

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for i, beacon in enumerate(self.beacon):
            if beacon.id in seen:
                raise Broken(("beacon", i, "id"), "duplicate beacon id", beacon.id)
            seen.add(beacon.id)
        total = len(self.beacon) + (self.targets.count if self.targets else 0)
        if total < 2:
            key = "[[beacon]] / [targets] count"
            raise Broken((), "a mission needs at least 2 targets", total, key=key, raw=False)
        if total > self.drone.max_beacons:
            rule = f"is below the {total} targets"
            raise Broken(("drone", "max_beacons"), rule, self.drone.max_beacons, raw=False)
        if self.geofence is not None and not self.geofence.contains(*self.drone.start):
            rule = "must be inside the [geofence]"
            raise Broken(("drone", "start"), rule, list(self.drone.start), raw=False)


@dataclass(frozen=True)
class Scenario:
    mission: MissionConfig
    drone: DroneConfig
    radio: RadioConfig
    navigation: NavigationConfig
    explicit_beacons: tuple[BeaconSpec, ...] = ()
    targets: TargetsSpec | None = None
    source: str = "<memory>"
    beacons: tuple[BeaconSpec, ...] = field(default=())
    """Every target of the mission: the explicit ones, then the drawn ones."""
    geofence: GeofenceConfig | None = None
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)

    def with_seed(self, seed: int) -> Scenario:
        """The same scenario with another seed (random targets drawn anew)."""
        if seed < 0:
            raise ScenarioError(self.source, "--seed", seed, "must be >= 0")
        return replace(
            self,
            mission=msgspec.structs.replace(self.mission, seed=seed),
            beacons=_resolve_beacons(self.explicit_beacons, self.targets, seed),
        )

    def beacon_ids(self) -> tuple[str, ...]:
        return tuple(b.id for b in self.beacons)


def load_scenario(path: str | Path, seed: int | None = None) -> Scenario:
    """Load and validate a scenario file; ``seed`` overrides ``[mission] seed``."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(source, "(file)", MISSING, f"cannot be read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            source, "(file)", MISSING, f"is not a text (UTF-8) file: byte {exc.start} is not text"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "(file)", MISSING, f"is not valid TOML: {exc}") from None
    scenario = parse_scenario(data, source)
    if seed is not None:
        scenario = scenario.with_seed(seed)
    return scenario


def parse_scenario(data: Mapping[str, Any], source: str = "<memory>") -> Scenario:
    """Validate an already-parsed TOML document (see :func:`load_scenario`)."""
    radio = data.get("radio")
    if isinstance(radio, dict) and isinstance(preset := radio.get("preset"), str):
        data = {**data, "radio": {**RADIO_PRESETS.get(preset, {}), **radio}}
    file = convert(data, _File, source)
    return Scenario(
        mission=file.mission,
        drone=file.drone,
        radio=file.radio,
        navigation=file.navigation,
        explicit_beacons=file.beacon,
        targets=file.targets,
        source=source,
        geofence=file.geofence,
        beacons=_resolve_beacons(file.beacon, file.targets, file.mission.seed),
        safety=file.safety,
        vehicle=parse_vehicle(file.vehicle, source),
    )


def _resolve_beacons(
    explicit: tuple[BeaconSpec, ...], targets: TargetsSpec | None, seed: int
) -> tuple[BeaconSpec, ...]:
    if targets is None:
        return explicit
    # A stream of its own, so that the group drawn never depends on how much noise
    # another part of the program has drawn from the mission seed.
    rng = np.random.default_rng([seed, 0x7A12])
    xmin, ymin, xmax, ymax = targets.area
    xs = rng.uniform(xmin, xmax, targets.count)
    ys = rng.uniform(ymin, ymax, targets.count)
    speeds = rng.uniform(targets.speed_range[0], targets.speed_range[1], targets.count)
    taken = {b.id for b in explicit}
    drawn: list[BeaconSpec] = []
    number = 1
    width = max(2, len(str(len(explicit) + targets.count)))
    for x, y, speed in zip(xs, ys, speeds, strict=True):
        while f"b{number:0{width}d}" in taken:
            number += 1
        ident = f"b{number:0{width}d}"
        taken.add(ident)
        velocity = (
            float(speed * math.cos(targets.direction_rad)),
            float(speed * math.sin(targets.direction_rad)),
        )
        if targets.schedule:
            segments = tuple(
                Segment((velocity[0] * f, velocity[1] * f), d) for f, d in targets.schedule
            )
            spec = BeaconSpec(id=ident, position=(float(x), float(y)), segments=segments)
        else:
            spec = BeaconSpec(id=ident, position=(float(x), float(y)), velocity=velocity)
        drawn.append(spec)
    return explicit + tuple(drawn)
