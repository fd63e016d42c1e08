"""The scenario file (TOML, INTERFACES.md) loaded into typed, frozen configuration.

``load_scenario(path)`` reads the file, checks every value against its rule and returns a
:class:`Scenario`; anything wrong raises :class:`ScenarioError` naming the file, the key,
the value and the rule. Random targets (``[targets]``) are drawn here, from the mission
seed, so every program that loads the same file with the same seed sees the same group.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import MISSING, KeyNameError, ScenarioError
from shared.keys import check_name
from shared.vehicle_config import VehicleConfig, parse_vehicle

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class MissionConfig:
    name: str = "mission"
    duration_s: float = 120.0
    seed: int = 1
    dt_s: float = 0.1


@dataclass(frozen=True)
class DroneConfig:
    id: str = "d1"
    start: Vec2 = (0.0, 0.0)
    heading_rad: float = 3.0 * math.pi / 2.0
    altitude_m: float = 5.0
    z_min_m: float = 2.0
    z_max_m: float = 30.0
    camera_fov_rad: float = math.pi / 2.0
    v_max: float = 0.5
    u_max: float = 1.0
    w_max: float = 1.0
    strategy: str = "pursuit"
    max_beacons: int = 2000
    """The largest group the drone accepts; beacons past it are dropped and counted."""


@dataclass(frozen=True)
class RadioConfig:
    """``[radio]``: the nominal model of eq. (4) (what the drone is told: ``tx_power_dbm``,
    ``path_loss_exponent``, ``shadowing_sigma_db``, ``rate_hz``) and the simulated channel
    beyond it (what only the simulated beacons use, :mod:`shared.channel`). ``preset``
    names a set of channel values; keys given beside it override them."""

    tx_power_dbm: float = -40.0
    path_loss_exponent: float = 2.0
    shadowing_sigma_db: float = 0.0
    rate_hz: float = 10.0
    preset: str = "paper"
    tx_offset_db: float = 0.0
    """Each beacon's true p_t is drawn uniformly within ± this of ``tx_power_dbm``."""
    path_loss_exponent_spread: float = 0.0
    """Each beacon's true ε is drawn uniformly within ± this of ``path_loss_exponent``."""
    shadowing_decorrelation_m: float = 0.0
    """0: i.i.d. shadowing per reading (the paper); > 0: a spatial field over the drone's
    position with correlation exp(−d / this) (Gudmundson)."""
    fading_k_db: float = math.inf
    """Rician K factor of fast fading, independent per reading; inf: no fading."""
    quantization_db: float = 0.0
    """Readings are rounded to multiples of this (1.0: integer dBm); 0: not rounded."""
    loss_rate: float = 0.0
    """Probability that a reading is lost."""
    sensitivity_dbm: float = -200.0
    """Readings below this are not heard."""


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


@dataclass(frozen=True)
class NavigationConfig:
    """Parameters of the navigation law (6) and of Algorithm 1 (the paper's Table 2)."""

    d0_m: float = 1.0
    gamma: float = 1.0
    delta: float = 0.1
    k_estimates: int = 5
    stop_threshold_m: float = 0.2


@dataclass(frozen=True)
class BeaconSpec:
    id: str
    position: Vec2
    velocity: Vec2 = (0.0, 0.0)


@dataclass(frozen=True)
class TargetsSpec:
    count: int
    area: tuple[float, float, float, float] = (0.0, 0.0, 10.0, 10.0)
    speed_range: Vec2 = (0.0, 0.0)
    direction_rad: float = 0.0


@dataclass(frozen=True)
class GeofenceConfig:
    """``[geofence]``: a circle ``[x, y, r]`` or a polygon ``[[x, y], …]`` (one of them)
    that the drone never leaves (drone.safety)."""

    circle: tuple[float, float, float] | None = None
    polygon: tuple[Vec2, ...] | None = None


@dataclass(frozen=True)
class SafetyConfig:
    """``[safety]``: no horizontal motion while the newest RSSI is older than this."""

    stale_limit_s: float = 1.0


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
        mission = replace(self.mission, seed=seed)
        return replace(
            self,
            mission=mission,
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
    r = _Reader(source)
    r.known_keys(
        "",
        data,
        {
            "mission",
            "drone",
            "radio",
            "navigation",
            "beacon",
            "targets",
            "geofence",
            "safety",
            "vehicle",
        },
    )

    m = r.table(data, "mission")
    mdf = MissionConfig()
    mission = MissionConfig(
        name=r.name(m, "mission", "name", mdf.name),
        duration_s=r.number(
            m, "mission", "duration_s", mdf.duration_s, lambda x: x > 0, "must be > 0"
        ),
        seed=r.integer(m, "mission", "seed", mdf.seed, lambda x: x >= 0, "must be >= 0"),
        dt_s=r.number(m, "mission", "dt_s", mdf.dt_s, lambda x: 0 < x <= 10, "must be in (0, 10]"),
    )
    r.known_keys("mission", m, {"name", "duration_s", "seed", "dt_s"})

    d = r.table(data, "drone")
    dflt = DroneConfig()
    z_min = r.number(d, "drone", "z_min_m", dflt.z_min_m, lambda x: x >= 0, "must be >= 0")
    z_max = r.number(d, "drone", "z_max_m", dflt.z_max_m, lambda x: x > 0, "must be > 0")
    if z_min > z_max:
        raise ScenarioError(source, "[drone] z_min_m", z_min, f"must be <= z_max_m ({z_max})")
    drone = DroneConfig(
        id=r.name(d, "drone", "id", dflt.id),
        start=r.vec2(d, "drone", "start", dflt.start),
        heading_rad=r.number(d, "drone", "heading_rad", dflt.heading_rad),
        altitude_m=r.number(
            d,
            "drone",
            "altitude_m",
            dflt.altitude_m,
            lambda x: z_min <= x <= z_max,
            f"must be within [z_min_m, z_max_m] = [{z_min}, {z_max}]",
        ),
        z_min_m=z_min,
        z_max_m=z_max,
        camera_fov_rad=r.number(
            d,
            "drone",
            "camera_fov_rad",
            dflt.camera_fov_rad,
            lambda x: 0 < x < math.pi,
            "must be in (0, π)",
        ),
        v_max=r.number(d, "drone", "v_max", dflt.v_max, lambda x: x > 0, "must be > 0"),
        u_max=r.number(d, "drone", "u_max", dflt.u_max, lambda x: x > 0, "must be > 0"),
        w_max=r.number(d, "drone", "w_max", dflt.w_max, lambda x: x > 0, "must be > 0"),
        strategy=r.string(d, "drone", "strategy", dflt.strategy),
        max_beacons=r.integer(
            d, "drone", "max_beacons", dflt.max_beacons, lambda x: x >= 2, "must be >= 2"
        ),
    )
    r.known_keys("drone", d, set(DroneConfig.__dataclass_fields__))

    radio = r.radio(r.table(data, "radio"))

    n = r.table(data, "navigation")
    ndf = NavigationConfig()
    navigation = NavigationConfig(
        d0_m=r.number(n, "navigation", "d0_m", ndf.d0_m, lambda x: x >= 0, "must be >= 0"),
        gamma=r.number(n, "navigation", "gamma", ndf.gamma, lambda x: x > 0, "must be > 0"),
        delta=r.number(n, "navigation", "delta", ndf.delta, lambda x: x > 0, "must be > 0"),
        k_estimates=r.integer(
            n, "navigation", "k_estimates", ndf.k_estimates, lambda x: x >= 2, "must be >= 2"
        ),
        stop_threshold_m=r.number(
            n,
            "navigation",
            "stop_threshold_m",
            ndf.stop_threshold_m,
            lambda x: x > 0,
            "must be > 0",
        ),
    )
    r.known_keys("navigation", n, set(NavigationConfig.__dataclass_fields__))

    explicit = r.beacons(data.get("beacon", []))
    targets = r.targets(data["targets"]) if "targets" in data else None
    total = len(explicit) + (targets.count if targets else 0)
    if total < 2:
        raise ScenarioError(
            source, "[[beacon]] / [targets] count", total, "a mission needs at least 2 targets"
        )
    if total > drone.max_beacons:
        raise ScenarioError(
            source, "[drone] max_beacons", drone.max_beacons, f"is below the {total} targets"
        )
    geofence = r.geofence(data["geofence"]) if "geofence" in data else None
    if geofence is not None and not _fence_holds(geofence, drone.start):
        raise ScenarioError(
            source, "[drone] start", list(drone.start), "must be inside the [geofence]"
        )
    sf = r.table(data, "safety")
    r.known_keys("safety", sf, set(SafetyConfig.__dataclass_fields__))
    safety = SafetyConfig(
        stale_limit_s=r.number(
            sf,
            "safety",
            "stale_limit_s",
            SafetyConfig().stale_limit_s,
            lambda x: x > 0,
            "must be > 0",
        )
    )
    return Scenario(
        mission=mission,
        drone=drone,
        radio=radio,
        navigation=navigation,
        explicit_beacons=explicit,
        targets=targets,
        source=source,
        beacons=_resolve_beacons(explicit, targets, mission.seed),
        geofence=geofence,
        safety=safety,
        vehicle=parse_vehicle(data.get("vehicle"), source),
    )


def _fence_holds(fence: GeofenceConfig, point: Vec2) -> bool:
    x, y = point
    if fence.circle is not None:
        cx, cy, r = fence.circle
        return math.hypot(x - cx, y - cy) <= r
    vertices = fence.polygon or ()
    inside = False
    for i in range(len(vertices)):
        (x1, y1), (x2, y2) = vertices[i - 1], vertices[i]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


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
        drawn.append(BeaconSpec(id=ident, position=(float(x), float(y)), velocity=velocity))
    return explicit + tuple(drawn)


class _Reader:
    """Typed reads of TOML values, each raising ScenarioError with file, key and rule."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: object, rule: str) -> ScenarioError:
        return ScenarioError(self.source, key, value, rule)

    def table(self, data: Mapping[str, Any], name: str) -> Mapping[str, Any]:
        value = data.get(name, {})
        if not isinstance(value, dict):
            raise self.fail(f"[{name}]", value, "must be a table")
        return value

    def known_keys(self, section: str, table: Mapping[str, Any], known: set[str]) -> None:
        for key in table:
            if key not in known:
                where = f"[{section}] {key}" if section else key
                raise self.fail(
                    where, table[key], f"unknown key (known: {', '.join(sorted(known))})"
                )

    def number(
        self,
        table: Mapping[str, Any],
        section: str,
        key: str,
        default: float,
        rule: Callable[[float], bool] | None = None,
        text: str = "",
    ) -> float:
        value = table.get(key, default)
        where = f"[{section}] {key}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, value, "must be a number")
        number = float(value)
        if not math.isfinite(number):
            raise self.fail(where, value, "must be a finite number")
        if rule is not None and not rule(number):
            raise self.fail(where, value, text)
        return number

    def integer(
        self,
        table: Mapping[str, Any],
        section: str,
        key: str,
        default: int,
        rule: Callable[[int], bool] | None = None,
        text: str = "",
    ) -> int:
        value = table.get(key, default)
        where = f"[{section}] {key}"
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, value, "must be an integer")
        if rule is not None and not rule(value):
            raise self.fail(where, value, text)
        return value

    def string(self, table: Mapping[str, Any], section: str, key: str, default: str) -> str:
        value = table.get(key, default)
        if not isinstance(value, str) or not value:
            raise self.fail(f"[{section}] {key}", value, "must be a non-empty string")
        return value

    def name(self, table: Mapping[str, Any], section: str, key: str, default: str) -> str:
        value = self.string(table, section, key, default)
        try:
            return check_name(key, value)
        except KeyNameError:
            raise self.fail(
                f"[{section}] {key}", value, "must be 1-64 letters, digits, '_' or '-'"
            ) from None

    def vec(self, value: object, where: str, size: int) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != size:
            raise self.fail(where, value, f"must be an array of {size} numbers")
        out: list[float] = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int | float):
                raise self.fail(where, value, f"must be an array of {size} numbers")
            if not math.isfinite(float(item)):
                raise self.fail(where, value, "must hold finite numbers")
            out.append(float(item))
        return tuple(out)

    def radio(self, rd: Mapping[str, Any]) -> RadioConfig:
        self.known_keys("radio", rd, set(RadioConfig.__dataclass_fields__))
        preset = self.string(rd, "radio", "preset", RadioConfig.preset)
        if preset not in RADIO_PRESETS:
            raise self.fail("[radio] preset", preset, f"must be one of {', '.join(RADIO_PRESETS)}")
        base = replace(RadioConfig(), preset=preset, **RADIO_PRESETS[preset])

        def number(key: str, rule: Callable[[float], bool], text: str) -> float:
            return self.number(rd, "radio", key, getattr(base, key), rule, text)

        fading = rd.get("fading_k_db", base.fading_k_db)
        if not (isinstance(fading, float) and fading == math.inf):
            fading = number("fading_k_db", lambda x: -30 <= x <= 60, "must be in [-30, 60] or inf")
        eps = number("path_loss_exponent", lambda x: 0 < x <= 10, "must be in (0, 10]")
        return replace(
            base,
            tx_power_dbm=number("tx_power_dbm", lambda x: -150 <= x <= 50, "must be in [-150, 50]"),
            path_loss_exponent=eps,
            shadowing_sigma_db=number(
                "shadowing_sigma_db", lambda x: 0 <= x <= 30, "must be in [0, 30]"
            ),
            rate_hz=number("rate_hz", lambda x: 0 < x <= 1000, "must be in (0, 1000]"),
            tx_offset_db=number("tx_offset_db", lambda x: 0 <= x <= 30, "must be in [0, 30]"),
            path_loss_exponent_spread=number(
                "path_loss_exponent_spread",
                lambda x: 0 <= x < eps,
                "must be >= 0 and below path_loss_exponent",
            ),
            shadowing_decorrelation_m=number(
                "shadowing_decorrelation_m", lambda x: 0 <= x <= 1e4, "must be in [0, 10000]"
            ),
            fading_k_db=fading,
            quantization_db=number("quantization_db", lambda x: 0 <= x <= 10, "must be in [0, 10]"),
            loss_rate=number("loss_rate", lambda x: 0 <= x < 1, "must be in [0, 1)"),
            sensitivity_dbm=number(
                "sensitivity_dbm", lambda x: -200 <= x <= 50, "must be in [-200, 50]"
            ),
        )

    def geofence(self, table: object) -> GeofenceConfig:
        if not isinstance(table, dict):
            raise self.fail("[geofence]", table, "must be a table")
        self.known_keys("geofence", table, {"circle", "polygon"})
        if ("circle" in table) == ("polygon" in table):
            raise self.fail("[geofence]", table, "needs exactly one of circle or polygon")
        if "circle" in table:
            x, y, r = self.vec(table["circle"], "[geofence] circle", 3)
            if not r > 0:
                raise self.fail("[geofence] circle", table["circle"], "radius must be > 0")
            return GeofenceConfig(circle=(x, y, r))
        items = table["polygon"]
        if not isinstance(items, list) or len(items) < 3:
            raise self.fail("[geofence] polygon", items, "must be an array of >= 3 [x, y]")
        vertices = tuple(
            (p[0], p[1])
            for p in (self.vec(v, f"[geofence] polygon[{i}]", 2) for i, v in enumerate(items))
        )
        area = sum(
            x1 * y2 - x2 * y1
            for (x1, y1), (x2, y2) in zip(vertices, vertices[1:] + vertices[:1], strict=True)
        )
        if abs(area) <= 1e-9:
            raise self.fail("[geofence] polygon", items, "must enclose an area")
        return GeofenceConfig(polygon=vertices)

    def vec2(self, table: Mapping[str, Any], section: str, key: str, default: Vec2) -> Vec2:
        if key not in table:
            return default
        x, y = self.vec(table[key], f"[{section}] {key}", 2)
        return (x, y)

    def beacons(self, items: object) -> tuple[BeaconSpec, ...]:
        if not isinstance(items, list):
            raise self.fail("[[beacon]]", items, "must be an array of tables")
        out: list[BeaconSpec] = []
        seen: set[str] = set()
        for index, item in enumerate(items, start=1):
            section = f"beacon #{index}"
            if not isinstance(item, dict):
                raise self.fail(f"[{section}]", item, "must be a table")
            if "id" not in item:
                raise self.fail(f"[{section}] id", MISSING, "is required")
            ident = self.name(item, section, "id", "")
            if ident in seen:
                raise self.fail(f"[{section}] id", ident, "duplicate beacon id")
            seen.add(ident)
            if "position" not in item:
                raise self.fail(f"[{section}] position", MISSING, "is required")
            out.append(
                BeaconSpec(
                    id=ident,
                    position=self.vec2(item, section, "position", (0.0, 0.0)),
                    velocity=self.vec2(item, section, "velocity", (0.0, 0.0)),
                )
            )
            self.known_keys(section, item, {"id", "position", "velocity"})
        return tuple(out)

    def targets(self, table: object) -> TargetsSpec:
        if not isinstance(table, dict):
            raise self.fail("[targets]", table, "must be a table")
        if "count" not in table:
            raise self.fail("[targets] count", MISSING, "is required")
        count = self.integer(table, "targets", "count", 0, lambda x: x >= 1, "must be >= 1")
        area = TargetsSpec(count).area
        if "area" in table:
            x0, y0, x1, y1 = self.vec(table["area"], "[targets] area", 4)
            if not (x0 < x1 and y0 < y1):
                raise self.fail(
                    "[targets] area",
                    table["area"],
                    "must be [xmin, ymin, xmax, ymax] with xmin < xmax, ymin < ymax",
                )
            area = (x0, y0, x1, y1)
        speed = self.vec2(table, "targets", "speed_range", (0.0, 0.0))
        if not 0 <= speed[0] <= speed[1]:
            raise self.fail(
                "[targets] speed_range", list(speed), "must be [lo, hi] with 0 <= lo <= hi"
            )
        direction = self.number(table, "targets", "direction_rad", 0.0)
        self.known_keys("targets", table, {"count", "area", "speed_range", "direction_rad"})
        return TargetsSpec(count=count, area=area, speed_range=speed, direction_rad=direction)
