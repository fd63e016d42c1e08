"""``[vehicle]`` and ``--vehicle``."""

from __future__ import annotations

import pytest

from shared.errors import ScenarioError
from shared.scenario import parse_scenario
from shared.vehicle_config import (
    Endpoint,
    VehicleConfig,
    VehicleFlagError,
    endpoint_of,
    vehicle_from_flag,
)

pytestmark = pytest.mark.pure

BASE = {"targets": {"count": 3}}


def _vehicle(table: object) -> VehicleConfig:
    return parse_scenario({**BASE, "vehicle": table}, "m.toml").vehicle


def test_the_default_is_the_unicycle() -> None:
    assert parse_scenario(BASE).vehicle == VehicleConfig()
    assert VehicleConfig().kind == "unicycle"


def test_a_mavlink_vehicle_with_origin() -> None:
    v = _vehicle({"kind": "mavlink", "connection": "udp:127.0.0.1:14550", "origin": [1, 2.5]})
    assert v == VehicleConfig("mavlink", "udp:127.0.0.1:14550", (1.0, 2.5))


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"kind": "boat"}, "[vehicle] kind"),
        ({"connection": "tcp:127.0.0.1"}, "[vehicle] connection"),
        ({"connection": "tcp:127.0.0.1:70000"}, "[vehicle] connection"),
        ({"connection": 5760}, "[vehicle] connection"),
        ({"origin": [1.0]}, "[vehicle] origin"),
        ({"origin": [1.0, float("nan")]}, "[vehicle] origin"),
        ({"speed": 3}, "[vehicle] speed"),
        ("mavlink", "[vehicle]"),
    ],
)
def test_bad_vehicle_values_name_the_key(table: object, key: str) -> None:
    with pytest.raises(ScenarioError) as err:
        _vehicle(table)
    assert err.value.key == key and str(err.value).startswith("m.toml: ")


def test_serial_and_network_endpoints() -> None:
    assert endpoint_of("/dev/ttyACM0:921600") == Endpoint("/dev/ttyACM0", 921600)
    assert endpoint_of("/dev/ttyUSB0") == Endpoint("/dev/ttyUSB0", 57600)
    assert endpoint_of("tcp:127.0.0.1:5760") == Endpoint("tcp:127.0.0.1:5760")


def test_the_flag_overrides_kind_and_connection() -> None:
    base = VehicleConfig(origin=(1.0, 1.0))
    flown = vehicle_from_flag(base, "mavlink:tcp:127.0.0.1:5770")
    assert flown == VehicleConfig("mavlink", "tcp:127.0.0.1:5770", (1.0, 1.0))
    assert vehicle_from_flag(flown, "unicycle").kind == "unicycle"
    assert vehicle_from_flag(base, None) is base
    for bad in ("mavlink", "px4:tcp:1.2.3.4:1", "mavlink:nowhere"):
        with pytest.raises(VehicleFlagError, match="--vehicle"):
            vehicle_from_flag(base, bad)
