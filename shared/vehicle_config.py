"""``[vehicle]`` of a scenario, and the drone program's ``--vehicle`` flag: which vehicle
the drone commands.

    [vehicle]
    kind = "unicycle"                  # the simulated vehicle of eq. (1) (default)
    kind = "mavlink"                   # a flight controller over MAVLink
    connection = "tcp:127.0.0.1:5760"  # or "udp:HOST:PORT", or a serial "/dev/ttyACM0:57600"
    origin = [0.0, 0.0]                # mission-frame point of the autopilot's local
                                       # origin (its home); default: [drone] start

``--vehicle unicycle`` or ``--vehicle mavlink:CONNECTION`` overrides ``kind`` and
``connection`` (:func:`vehicle_from_flag`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from shared.errors import RangecoverError, ScenarioError

KINDS = ("unicycle", "mavlink")
DEFAULT_CONNECTION = "tcp:127.0.0.1:5760"
DEFAULT_BAUD = 57600
_NETWORK = re.compile(r"^(tcp|tcpin|udp|udpin|udpout):([A-Za-z0-9.\-]+):(\d{1,5})$")
_SERIAL = re.compile(r"^(/[^:]+|COM\d+)(?::(\d{3,7}))?$")


class VehicleFlagError(RangecoverError):
    """``--vehicle`` is not ``unicycle`` nor ``mavlink:CONNECTION``."""

    def __init__(self, value: str, rule: str) -> None:
        super().__init__(f"--vehicle = {value!r}: {rule}")


@dataclass(frozen=True)
class VehicleConfig:
    kind: str = "unicycle"
    connection: str = DEFAULT_CONNECTION
    origin: tuple[float, float] | None = None
    """Mission-frame (x, y) of the autopilot's local NED origin; None: ``[drone] start``."""


@dataclass(frozen=True)
class Endpoint:
    """A connection string as pymavlink's ``mavlink_connection`` takes it."""

    device: str
    baud: int = DEFAULT_BAUD


def connection_rule(connection: str) -> str | None:
    """What is wrong with ``connection`` (None: nothing)."""
    network = _NETWORK.match(connection)
    if network is not None:
        port = int(network.group(3))
        return None if 0 < port < 65536 else "the port must be in 1..65535"
    serial = _SERIAL.match(connection)
    if serial is not None:
        baud = serial.group(2)
        return None if baud is None or int(baud) > 0 else "the baud rate must be > 0"
    return "must be tcp:HOST:PORT, udp:HOST:PORT (udpin/udpout/tcpin too) or a serial PATH:BAUD"


def endpoint_of(connection: str) -> Endpoint:
    """The pymavlink device and baud rate of a valid ``connection``."""
    serial = _SERIAL.match(connection)
    if serial is not None:
        baud = serial.group(2)
        return Endpoint(serial.group(1), int(baud) if baud else DEFAULT_BAUD)
    return Endpoint(connection)


def parse_vehicle(table: object, source: str) -> VehicleConfig:
    """``[vehicle]`` of a parsed TOML document (absent: the unicycle)."""
    if table is None:
        return VehicleConfig()
    if not isinstance(table, dict):
        raise ScenarioError(source, "[vehicle]", table, "must be a table")
    known = set(VehicleConfig.__dataclass_fields__)
    for key in table:
        if key not in known:
            raise ScenarioError(
                source, f"[vehicle] {key}", table[key], f"unknown key (known: {sorted(known)})"
            )
    kind = table.get("kind", "unicycle")
    if kind not in KINDS:
        raise ScenarioError(source, "[vehicle] kind", kind, f"must be one of {', '.join(KINDS)}")
    connection = table.get("connection", DEFAULT_CONNECTION)
    if not isinstance(connection, str):
        raise ScenarioError(source, "[vehicle] connection", connection, "must be a string")
    rule = connection_rule(connection)
    if rule is not None:
        raise ScenarioError(source, "[vehicle] connection", connection, rule)
    return VehicleConfig(kind, connection, _origin(table, source))


def _origin(table: Mapping[str, Any], source: str) -> tuple[float, float] | None:
    if "origin" not in table:
        return None
    value = table["origin"]
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not all(math.isfinite(float(v)) for v in value)
    ):
        raise ScenarioError(source, "[vehicle] origin", value, "must be an array of 2 numbers")
    return (float(value[0]), float(value[1]))


def vehicle_from_flag(config: VehicleConfig, flag: str | None) -> VehicleConfig:
    """``config`` with ``--vehicle FLAG`` applied (None: unchanged)."""
    if flag is None:
        return config
    if flag == "unicycle":
        return replace(config, kind="unicycle")
    kind, sep, connection = flag.partition(":")
    if kind != "mavlink" or not sep:
        raise VehicleFlagError(flag, "must be unicycle or mavlink:CONNECTION")
    rule = connection_rule(connection)
    if rule is not None:
        raise VehicleFlagError(flag, rule)
    return replace(config, kind="mavlink", connection=connection)
