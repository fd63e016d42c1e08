"""Every Zenoh key expression of a mission, built in one place.

The key space of a mission is ``rangecover/<mission>/…`` (docs/interfaces.md). No other
module writes a key as a string literal: they call these functions, so a rename is one
edit and two missions on one machine can never share a key.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from shared.errors import KeyNameError

ROOT = "rangecover"

NAME_PATTERN = r"\A[A-Za-z0-9_\-]{1,64}\Z"
"""Mission names and ids become key chunks: no '/', '*', '$', '?', '#' or spaces."""
_NAME = re.compile(NAME_PATTERN)


def is_name(name: str) -> bool:
    """Whether ``name`` can be a key chunk (a mission name or an id)."""
    return _NAME.fullmatch(name) is not None


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it is a valid key chunk, else raise :class:`KeyNameError`."""
    if not is_name(name):
        raise KeyNameError(kind, name)
    return name


def mission_prefix(mission: str) -> str:
    return f"{ROOT}/{check_name('mission', mission)}"


def mission_all(mission: str) -> str:
    """Everything a mission publishes (what the recorder subscribes to)."""
    return f"{mission_prefix(mission)}/**"


def beacon_rssi(mission: str, beacon: str) -> str:
    return f"{mission_prefix(mission)}/beacon/{check_name('beacon', beacon)}/rssi"


def beacon_all(mission: str, beacon: str) -> str:
    """Every key under one beacon (what the secure profile lets that beacon put)."""
    return f"{mission_prefix(mission)}/beacon/{check_name('beacon', beacon)}/**"


def all_beacon_rssi(mission: str) -> str:
    return f"{mission_prefix(mission)}/beacon/*/rssi"


def drone_all(mission: str, drone: str) -> str:
    """Every key under one drone (its state, estimate and ``cmd``)."""
    return f"{mission_prefix(mission)}/drone/{check_name('drone', drone)}/**"


def drone_state(mission: str, drone: str) -> str:
    return f"{mission_prefix(mission)}/drone/{check_name('drone', drone)}/state"


def drone_estimate(mission: str, drone: str) -> str:
    return f"{mission_prefix(mission)}/drone/{check_name('drone', drone)}/estimate"


def drone_cmd(mission: str, drone: str) -> str:
    return f"{mission_prefix(mission)}/drone/{check_name('drone', drone)}/cmd"


def truth_beacon(mission: str, beacon: str) -> str:
    return f"{mission_prefix(mission)}/truth/beacon/{check_name('beacon', beacon)}"


def all_truth_beacons(mission: str) -> str:
    return f"{mission_prefix(mission)}/truth/beacon/*"


def truth_drone(mission: str, drone: str) -> str:
    return f"{mission_prefix(mission)}/truth/drone/{check_name('drone', drone)}"


def all_truth_drones(mission: str) -> str:
    return f"{mission_prefix(mission)}/truth/drone/*"


def alive(mission: str, role: str, ident: str) -> str:
    return f"{mission_prefix(mission)}/alive/{check_name('role', role)}/{check_name('id', ident)}"


def all_alive(mission: str) -> str:
    return f"{mission_prefix(mission)}/alive/**"


def all_alive_role(mission: str, role: str) -> str:
    return f"{mission_prefix(mission)}/alive/{check_name('role', role)}/*"


def log(mission: str, role: str, ident: str) -> str:
    """Where a process publishes its log lines (:class:`shared.messages.LogRecord`)."""
    return f"{mission_prefix(mission)}/log/{check_name('role', role)}/{check_name('id', ident)}"


def chunks_after_prefix(mission: str, key: str) -> list[str] | None:
    """Split ``key`` into its chunks after the mission prefix, or None if outside it."""
    prefix = mission_prefix(mission) + "/"
    if not key.startswith(prefix):
        return None
    return key[len(prefix) :].split("/")


def rssi_key_reader(mission: str) -> Callable[[str], str | None]:
    """A function from a key to the beacon id of a ``beacon/<id>/rssi`` key of
    ``mission``, or None for any other key; the prefix is built once, as the drone calls
    it for every sample (a thousand beacons: 10 000 a second)."""
    prefix = f"{mission_prefix(mission)}/beacon/"
    suffix = "/rssi"
    shortest = len(prefix) + len(suffix)

    def beacon_of(key: str) -> str | None:
        if len(key) < shortest or not key.startswith(prefix) or not key.endswith(suffix):
            return None
        beacon = key[len(prefix) : -len(suffix)]
        return None if "/" in beacon else beacon

    return beacon_of


def alive_of_key(mission: str, key: str) -> tuple[str, str] | None:
    """(role, id) of an ``alive/<role>/<id>`` key, or None for any other key."""
    chunks = chunks_after_prefix(mission, key)
    if chunks is None or len(chunks) != 3 or chunks[0] != "alive":
        return None
    return chunks[1], chunks[2]


def log_of_key(mission: str, key: str) -> tuple[str, str] | None:
    """(role, id) of a ``log/<role>/<id>`` key, or None for any other key."""
    chunks = chunks_after_prefix(mission, key)
    if chunks is None or len(chunks) != 3 or chunks[0] != "log":
        return None
    return chunks[1], chunks[2]


def drone_autopilot(mission: str, drone: str, name: str) -> str:
    """Where the drone republishes its autopilot's own telemetry (``name`` is one of
    :data:`shared.messages.AUTOPILOT_MESSAGE_TYPES`: heartbeat, local_position_ned, …)."""
    head = f"{mission_prefix(mission)}/drone/{check_name('drone', drone)}"
    return f"{head}/autopilot/{check_name('autopilot message', name)}"
