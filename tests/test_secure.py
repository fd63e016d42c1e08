"""The ``secure`` profile on real Zenoh sessions over real TLS (loopback): a router with
mTLS and access control, clients with certificates made by ``openssl``. Every rejection
is shown beside a positive control that the same path works when allowed."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
import zenoh.ext

from groundstation.secure import Device, client_config, devices, make_certs, router_config
from shared import keys
from shared.cached import CachedPublisher
from shared.messages import RssiSample, Truth, encode
from shared.session import free_loopback_port

pytestmark = [
    pytest.mark.timeout(120),
    pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed"),
]

MISSION = "sec"
BEACONS = ("b01", "b02")
SETTLE_S = 0.5


def _open(config: dict[str, Any]) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


@dataclass
class Net:
    certs: Path
    rogue: Path
    endpoint: str
    router: zenoh.Session

    def client(self, device: Device, certs: Path | None = None) -> zenoh.Session:
        return _open(client_config(certs or self.certs, device, self.endpoint))


@pytest.fixture(scope="module")
def net(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Net]:
    base = tmp_path_factory.mktemp("secure")
    certs = make_certs(base / "certs", devices("d1", BEACONS))
    rogue = make_certs(base / "rogue", [Device("beacon", "b01")])  # another CA, same CN
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    config = router_config(certs, mission=MISSION, drone="d1", beacons=BEACONS, listen=endpoint)
    router = _open(config)
    try:
        yield Net(certs, rogue, endpoint, router)
    finally:
        router.close()


@pytest.fixture
def drone(net: Net) -> Iterator[dict[str, Any]]:
    """A drone client that subscribes the RSSI, liveliness and (tries) truth, and serves cmd."""
    session = net.client(Device("drone", "d1"))
    got: dict[str, Any] = {"rssi": [], "truth": [], "alive": [], "cmd": []}
    subs = [
        session.declare_subscriber(
            keys.all_beacon_rssi(MISSION), lambda s: got["rssi"].append(str(s.key_expr))
        ),
        session.declare_subscriber(
            f"rangecover/{MISSION}/truth/**", lambda s: got["truth"].append(str(s.key_expr))
        ),
        session.liveliness().declare_subscriber(
            keys.all_alive_role(MISSION, "beacon"),
            lambda s: got["alive"].append(str(s.key_expr)),
        ),
    ]

    def serve(query: zenoh.Query) -> None:
        got["cmd"].append(str(query.key_expr))
        query.reply(query.key_expr, b'{"ok":true,"mode":"IDLE"}')

    queryable = session.declare_queryable(keys.drone_cmd(MISSION, "d1"), serve)
    time.sleep(SETTLE_S)
    try:
        yield got
    finally:
        for sub in subs:
            sub.undeclare()
        queryable.undeclare()
        session.close()


def _rssi(beacon: str) -> bytes:
    return encode(RssiSample(beacon=beacon, seq=0, stamp_ns=1, rssi_dbm=-50.0))


def test_a_client_without_a_certificate_cannot_connect(net: Net) -> None:
    config = client_config(net.certs, Device("beacon", "b01"), net.endpoint)
    tls = config["transport"]["link"]["tls"]
    del tls["connect_private_key"], tls["connect_certificate"]
    tls["enable_mtls"] = False
    with pytest.raises(zenoh.ZError):
        _open(config)


def test_a_certificate_from_another_ca_cannot_connect(net: Net) -> None:
    config = client_config(net.rogue, Device("beacon", "b01"), net.endpoint)
    # It trusts the real CA (so the router's certificate checks out) but shows its own.
    config["transport"]["link"]["tls"]["root_ca_certificate"] = str(net.certs / "ca.pem")
    with pytest.raises(zenoh.ZError):
        _open(config)


def test_plain_tcp_to_the_tls_port_cannot_connect(net: Net) -> None:
    tcp = net.endpoint.replace("tls/", "tcp/")
    with pytest.raises(zenoh.ZError):
        _open({"mode": "client", "connect": {"endpoints": [tcp]}})


def test_a_beacon_puts_only_its_own_rssi_and_token(net: Net, drone: dict[str, Any]) -> None:
    b01 = net.client(Device("beacon", "b01"))
    try:
        token_own = b01.liveliness().declare_token(keys.alive(MISSION, "beacon", "b01"))
        token_other = b01.liveliness().declare_token(keys.alive(MISSION, "beacon", "b02"))
        b01.put(keys.beacon_rssi(MISSION, "b01"), _rssi("b01"))  # allowed (control)
        b01.put(keys.beacon_rssi(MISSION, "b02"), _rssi("b02"))  # another beacon's key
        b01.put(keys.truth_beacon(MISSION, "b02"), b"{}")
        replies = list(
            b01.get(keys.drone_cmd(MISSION, "d1"), payload=b'{"command":"abort"}', timeout=1.0)
        )
        time.sleep(SETTLE_S)
        assert drone["rssi"] == [keys.beacon_rssi(MISSION, "b01")]
        assert drone["alive"] == [keys.alive(MISSION, "beacon", "b01")]
        assert drone["cmd"] == [], "a beacon's command reached the drone"
        assert all(r.ok is None for r in replies)
        token_own.undeclare()
        token_other.undeclare()
    finally:
        b01.close()


def test_only_the_ground_station_commands_and_the_drone_never_hears_truth(
    net: Net, drone: dict[str, Any]
) -> None:
    gs = net.client(Device("groundstation", "gs"))
    b02 = net.client(Device("beacon", "b02"))
    try:
        replies = list(
            gs.get(keys.drone_cmd(MISSION, "d1"), payload=b'{"command":"hold"}', timeout=5.0)
        )
        assert [r.ok is not None for r in replies] == [True]  # control: gs is answered
        truth = encode(Truth(id="b02", stamp_ns=1, position=(1.0, 2.0)))
        b02.put(keys.truth_beacon(MISSION, "b02"), truth)  # allowed to put its truth
        gs.put(keys.truth_beacon(MISSION, "b01"), truth)
        time.sleep(SETTLE_S)
        assert drone["cmd"] == [keys.drone_cmd(MISSION, "d1")]
        assert drone["truth"] == [], "the drone heard truth/**"
    finally:
        b02.close()
        gs.close()


def test_certs_command_writes_certificates_and_configs(tmp_path: Path) -> None:
    from groundstation.cli import main

    out = tmp_path / "c"
    assert main(["certs", str(out), "--mission", "m", "--beacon", "b01"]) == 0
    for cn in ("groundstation-gs", "drone-d1", "beacon-b01"):
        assert (out / f"{cn}.pem").is_file() and (out / f"{cn}.key").is_file()
        config = json.loads((out / "zenoh" / f"{cn}.json5").read_text())
        assert config["transport"]["link"]["tls"]["enable_mtls"] is True
        zenoh.Config.from_json5(json.dumps(config))  # Zenoh accepts it (strict keys)
    router = json.loads((out / "zenoh" / "router.json5").read_text())
    assert router["access_control"]["default_permission"] == "deny"
    zenoh.Config.from_json5(json.dumps(router))


def test_declared_publishers_reach_their_subscribers_through_the_router(
    net: Net, drone: dict[str, Any]
) -> None:
    """A declared publisher sends only once the router has told it of a subscriber (Zenoh
    1.x writer-side filtering), so the rules must let the router tell each device of the
    subscribers of its own keys — and only of those."""
    gs = net.client(Device("groundstation", "gs"))
    b01 = net.client(Device("beacon", "b01"))
    drone_session = net.client(Device("drone", "d1"))
    heard: list[str] = []
    try:
        sub = gs.declare_subscriber(
            f"rangecover/{MISSION}/drone/d1/**", lambda s: heard.append(str(s.key_expr))
        )
        time.sleep(SETTLE_S)
        rssi_pub = b01.declare_publisher(keys.beacon_rssi(MISSION, "b01"))
        state_pub = drone_session.declare_publisher(keys.drone_state(MISSION, "d1"))
        time.sleep(SETTLE_S)
        rssi_pub.put(_rssi("b01"))
        state_pub.put(b"{}")
        time.sleep(SETTLE_S)
        assert drone["rssi"] == [keys.beacon_rssi(MISSION, "b01")], "beacon's RSSI lost"
        assert heard == [keys.drone_state(MISSION, "d1")], "the drone's state lost"
        rssi_pub.undeclare()
        state_pub.undeclare()
        sub.undeclare()
    finally:
        drone_session.close()
        b01.close()
        gs.close()


def test_a_restarted_drone_may_ask_for_its_own_truth_only(net: Net) -> None:
    gs = net.client(Device("groundstation", "gs"))
    drone_session = net.client(Device("drone", "d1"))
    truth = encode(Truth(id="d1", stamp_ns=1, position=(1.0, 2.0)))
    try:
        queryable = gs.declare_queryable(
            f"rangecover/{MISSION}/truth/**", lambda q: q.reply(q.key_expr, truth)
        )
        time.sleep(SETTLE_S)
        own = list(drone_session.get(keys.truth_drone(MISSION, "d1"), timeout=2.0))
        other = list(drone_session.get(keys.truth_beacon(MISSION, "b01"), timeout=1.0))
        assert [r.ok is not None for r in own] == [True]
        assert all(r.ok is None for r in other), "the drone read a beacon's truth"
        queryable.undeclare()
    finally:
        drone_session.close()
        gs.close()


def test_groundstation_command_with_the_secure_profile(
    net: Net, drone: dict[str, Any], tmp_path: Path
) -> None:
    from tests.mission_harness import run_module

    token_session = net.client(Device("drone", "d1"))
    token = token_session.liveliness().declare_token(keys.alive(MISSION, "drone", "d1"))
    try:
        for device in (Device("groundstation", "gs"), Device("beacon", "b01")):
            config = tmp_path / f"{device.role}.json5"
            config.write_text(json.dumps(client_config(net.certs, device, net.endpoint)))
            done = run_module(
                "groundstation", "command", "hold", "--mission", MISSION,
                "--zenoh-config", str(config), "--timeout", "3",
            )  # fmt: skip
            if device.role == "groundstation":
                assert (done.returncode, done.stdout.strip()) == (0, "IDLE"), done.stderr
            else:  # the access rules let only the ground station command the drone
                assert done.returncode == 1 and "IDLE" not in done.stdout, done.stderr
    finally:
        token.undeclare()
        token_session.close()


def test_certs_output_is_ignored_by_git_and_a_work_tree_is_warned_of(tmp_path: Path) -> None:
    import subprocess

    from tests.mission_harness import run_module

    repo = tmp_path / "repo"
    repo.mkdir()
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    inside = run_module("groundstation", "certs", str(repo / "keys"), "--beacon", "b01")
    assert inside.returncode == 0, inside.stderr
    assert "inside the git work tree" in inside.stderr and str(repo) in inside.stderr
    assert (repo / "keys" / "beacon-b01.key").is_file()
    status = subprocess.run(
        ["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=all"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert status.stdout == "", "git would add the private keys"
    outside = run_module("groundstation", "certs", str(tmp_path / "alone"), "--beacon", "b01")
    assert outside.returncode == 0 and "warning" not in outside.stderr


def test_a_late_recorder_fetches_the_cached_publishers_history_through_the_router(
    net: Net,
) -> None:
    """What a recorder cut off missed comes from the cached publishers (shared.cached) by
    queries on ``…/@adv/**``: the rules let the ground station ask the drone's and a
    beacon's caches and them answer, through the router with access control."""
    gs = net.client(Device("groundstation", "gs"))
    b01 = net.client(Device("beacon", "b01"))
    drone_session = net.client(Device("drone", "d1"))
    state_key, rssi_key = keys.drone_state(MISSION, "d1"), keys.beacon_rssi(MISSION, "b01")
    pubs = [
        CachedPublisher(drone_session, state_key, depth=50, budget_bytes=1 << 20, express=True),
        CachedPublisher(b01, rssi_key, depth=50, budget_bytes=1 << 20, express=False),
    ]
    try:
        time.sleep(SETTLE_S)
        for i in range(20):
            pubs[0].put(f'{{"n": {i}}}'.encode())
            pubs[1].put(_rssi("b01"))
        time.sleep(SETTLE_S)
        got: list[str] = []
        sub = zenoh.ext.declare_advanced_subscriber(
            gs,
            keys.mission_all(MISSION),
            lambda s: got.append(str(s.key_expr)),
            history=zenoh.ext.HistoryConfig(),
        )
        time.sleep(2 * SETTLE_S)
        sub.undeclare()
        assert got.count(state_key) == 20, f"{got.count(state_key)} of the drone's 20 states"
        assert got.count(rssi_key) == 20, f"{got.count(rssi_key)} of b01's 20 RSSI samples"
    finally:
        for pub in pubs:
            pub.undeclare()
        drone_session.close()
        b01.close()
        gs.close()
