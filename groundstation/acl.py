"""The access control of the ``secure`` profile's router (``default_permission: deny``),
subjects by certificate CN ``<role>-<id>``:

- a beacon may put only on ``beacon/<its id>/**`` (and its truth in simulation) and
  declare only its own liveliness token ``alive/beacon/<its id>``;
- only the ground station may query the drone's ``cmd``;
- the drone may subscribe to the beacons' RSSI and liveliness, never to ``truth/**``,
  and may put its own state, estimate, truth and logs, and answer commands; the one
  truth it may ask for is its own vehicle's (``get truth/drone/<id>``, for ``--resume``);
- every device may be told of the mission's subscriptions, without which a declared
  publisher never sends (Zenoh 1.x writer-side filtering);
- the drone's and each beacon's cached publishers may declare their caches, send
  heartbeats and answer the recorder's queries on their own keys' ``…/@adv/**``, and the
  ground station may ask there: what a cut-off recorder missed (shared.cached).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from shared.keys import (
    alive,
    all_alive_role,
    all_beacon_rssi,
    beacon_all,
    drone_all,
    drone_cmd,
    drone_estimate,
    drone_state,
    log,
    mission_all,
    truth_beacon,
    truth_drone,
)

GROUNDSTATION = "gs"
IN = ["ingress"]
OUT = ["egress"]
EVERY_MESSAGE = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


@dataclass(frozen=True)
class Device:
    role: str
    id: str

    @property
    def cn(self) -> str:
        return f"{self.role}-{self.id}"


def devices(drone: str, beacons: Iterable[str]) -> list[Device]:
    return [
        Device("groundstation", GROUNDSTATION),
        Device("drone", drone),
        *(Device("beacon", b) for b in beacons),
    ]


def cached(key_expr: str) -> str:
    """The key expression of the cache and heartbeat of the cached publishers on
    ``key_expr`` (zenoh-ext: ``<key>/@adv/…``)."""
    return f"{key_expr}/@adv/**"


class _Acl:
    """The rules, subjects and policies of one router, in the order they are made."""

    def __init__(self, mission: str) -> None:
        self.mission = mission
        self.rules: list[dict[str, Any]] = []
        self.subjects: list[dict[str, Any]] = []
        self.policies: list[dict[str, Any]] = []

    def allow(self, rule_id: str, messages: list[str], keys: list[str], flows: list[str]) -> str:
        rule = {"permission": "allow", "messages": messages, "flows": flows, "key_exprs": keys}
        self.rules.append({"id": rule_id, **rule})
        return rule_id

    def policy(self, cn: str, rule_ids: list[str]) -> None:
        self.subjects.append({"id": cn, "cert_common_names": [cn]})
        self.policies.append({"rules": rule_ids, "subjects": [cn]})

    def cache_rules(self, who: str, keys: Sequence[str]) -> list[str]:
        """What the cached publishers on ``keys`` need: declare their cache's queryable
        and send heartbeats (ingress), be asked for what a subscriber missed (egress: the
        recorder asks on ``<mission>/**/@adv/**``, wider than any one device's keys) and
        answer with the samples, which carry their own keys (ingress)."""
        adv = [cached(k) for k in keys]
        return [
            self.allow(f"{who}-cache", ["declare_queryable", "put", "reply"], adv, IN),
            self.allow(f"{who}-cache-replies", ["reply"], list(keys), IN),
            self.allow(f"{who}-cache-asked", ["query"], [cached(mission_all(self.mission))], OUT),
        ]

    def config(self) -> dict[str, Any]:
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": self.rules,
            "subjects": self.subjects,
            "policies": self.policies,
        }


def access_control(mission: str, drone: str, beacons: Sequence[str]) -> dict[str, Any]:
    """The router's ``access_control`` section for the mission's devices."""
    acl = _Acl(mission)
    # A cached publisher (shared.cached) answers a cut-off recorder's queries for what it
    # missed on ``<key>/@adv/…`` and sends heartbeats there; ``**`` never matches the
    # verbatim chunk ``@adv``, so those keys are named on their own.
    everything = [mission_all(mission), cached(mission_all(mission))]
    # Ground station: everything of the mission (it records, queries cmd, replays).
    gs = Device("groundstation", GROUNDSTATION).cn
    acl.policy(gs, [acl.allow("gs-all", EVERY_MESSAGE, everything, ["ingress", "egress"])])
    # A declared publisher sends only once the router has told it of a matching subscriber
    # (Zenoh 1.x writer-side filtering); a subscription such as the drone's
    # ``beacon/*/rssi`` or the recorder's ``**`` is wider than any one device's keys, so
    # every device may be told of every subscription of the mission. It learns which keys
    # are listened to, nothing more: what it may put is ruled above and below.
    told = acl.allow("told-of-subscribers", ["declare_subscriber"], everything, OUT)
    acl.policy(Device("drone", drone).cn, _drone_rules(acl, drone, told))
    for b in beacons:
        acl.policy(Device("beacon", b).cn, _beacon_rules(acl, b, drone, told))
    return acl.config()


def _drone_rules(acl: _Acl, drone: str, told: str) -> list[str]:
    """The drone hears the beacons (RSSI, liveliness), publishes its own keys, answers
    cmd."""
    m, allow = acl.mission, acl.allow
    puts = [
        drone_state(m, drone),
        drone_estimate(m, drone),
        truth_drone(m, drone),
        log(m, "drone", drone),
    ]
    beacons_alive = [all_alive_role(m, "beacon")]
    return [
        allow("drone-hear", ["declare_subscriber"], [all_beacon_rssi(m)], IN),
        allow("drone-rssi-in", ["put"], [all_beacon_rssi(m)], OUT),
        allow(
            "drone-live-sub",
            ["declare_liveliness_subscriber", "liveliness_query"],
            beacons_alive,
            IN,
        ),
        allow("drone-live-in", ["liveliness_token", "reply"], beacons_alive, OUT),
        allow("drone-token", ["liveliness_token"], [alive(m, "drone", drone)], IN),
        allow("drone-own", ["put"], puts, IN),
        *acl.cache_rules("drone", puts),
        told,
        allow("drone-cmd", ["declare_queryable", "reply"], [drone_all(m, drone)], IN),
        allow("drone-cmd-in", ["query"], [drone_cmd(m, drone)], OUT),
        # --resume: a restarted drone asks the recorder for its own vehicle's last pose.
        allow("drone-resume", ["query"], [truth_drone(m, drone)], IN),
        allow("drone-resume-in", ["reply"], [truth_drone(m, drone)], OUT),
    ]


def _beacon_rules(acl: _Acl, b: str, drone: str, told: str) -> list[str]:
    """A beacon: only its own keys, and the drone's true pose it follows in simulation."""
    m, allow, cn = acl.mission, acl.allow, Device("beacon", b).cn
    own = [beacon_all(m, b), truth_beacon(m, b)]
    return [
        allow(f"{cn}-put", ["put"], [*own, log(m, "beacon", b)], IN),
        *acl.cache_rules(cn, own),
        told,
        allow(f"{cn}-token", ["liveliness_token"], [alive(m, "beacon", b)], IN),
        allow(f"{cn}-sub", ["declare_subscriber"], [truth_drone(m, drone)], IN),
        allow(f"{cn}-in", ["put"], [truth_drone(m, drone)], OUT),
    ]
