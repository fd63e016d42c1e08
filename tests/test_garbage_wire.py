"""10 000 garbage payloads on the RSSI keys and 1 000 garbage commands on the drone's
cmd key, over real Zenoh, during a mission of real processes: the mission still reaches
its goal and the drone's DroneState.dropped counts every one of them."""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared import keys
from tests.mission_harness import Harness, write_scenario

pytestmark = pytest.mark.timeout(120)

RSSI_GARBAGE = 10_000
CMD_GARBAGE = 1_000
BEACONS = ("b01", "b02", "b03", "b04")


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    h = Harness(tmp_path, "garbage", time_scale=2.0)
    try:
        yield h
    finally:
        h.close()


def rssi_garbage(rng: random.Random, beacon: str) -> bytes:
    """Never a valid RssiSample of ``beacon`` (each is refused by decode or by the key
    check, so exactly one drop is counted per payload)."""
    kind = rng.randrange(5)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 80))
    good = {"beacon": beacon, "seq": 1, "stamp_ns": 1, "rssi_dbm": -50.0}
    if kind == 1:
        good["rssi_dbm"] = rng.choice([float("nan"), float("inf"), 1e308, "x", None])
    elif kind == 2:
        good["seq"] = rng.choice([-1, 2**64, "1", 1.5, None])
    elif kind == 3:
        good["beacon"] = rng.choice(["zz", "b/1", "", 3])  # wrong id: mismatch or decode
        if good["beacon"] == beacon:
            good["beacon"] = "zz"
    else:
        return json.dumps(rng.choice([[], {}, 1, "s", [good]])).encode()
    return json.dumps(good, allow_nan=True).encode()


def cmd_garbage(rng: random.Random) -> bytes:
    kind = rng.randrange(3)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 60))
    if kind == 1:
        return json.dumps({"command": rng.choice([1, None, [], "fly", "START", "lan d"])}).encode()
    return json.dumps(rng.choice([[], {}, "land", 3])).encode()


def test_garbage_on_rssi_and_cmd_keys_is_dropped_and_counted(harness: Harness) -> None:
    h = harness
    s = str(write_scenario(h.tmp_path / "s.toml", name=h.mission, count=4, duration=600.0))
    h.spawn("drone", "--scenario", s, "--autostart", name="drone")
    h.spawn("beacon", "--scenario", s, "--all", name="beacons")
    h.wait_alive("drone", ["d1"])
    h.wait_alive("beacon", BEACONS)
    h.wait_state("the drone hearing 4 beacons", lambda st: st.beacons == 4)

    rng = random.Random(5)
    block = zenoh.CongestionControl.BLOCK
    publishers = [
        h.session.declare_publisher(keys.beacon_rssi(h.mission, b), congestion_control=block)
        for b in BEACONS
    ]
    cmd_key = keys.drone_cmd(h.mission, "d1")
    answered = 0
    for i in range(RSSI_GARBAGE):
        b = i % len(BEACONS)
        publishers[b].put(rssi_garbage(rng, BEACONS[b]))
        if i % (RSSI_GARBAGE // CMD_GARBAGE) == 0:
            for reply in h.session.get(cmd_key, payload=cmd_garbage(rng), timeout=5.0):
                assert reply.ok is None, "a garbage command was accepted"
                answered += 1
    for pub in publishers:
        pub.undeclare()
    assert answered == CMD_GARBAGE

    def counted(st: object) -> bool:
        d = getattr(st, "dropped", {})
        rssi = sum(d.get(k, 0) for k in ("rssi/decode", "rssi/mismatch"))
        cmd = d.get("cmd/decode", 0) + d.get("cmd/refused", 0)
        return rssi >= RSSI_GARBAGE and cmd >= CMD_GARBAGE

    state = h.wait_state("the drone counting every garbage payload", counted, timeout_s=30)
    assert state.dropped["rssi/decode"] + state.dropped.get("rssi/mismatch", 0) == RSSI_GARBAGE
    assert state.dropped.get("cmd/decode", 0) + state.dropped.get("cmd/refused", 0) == CMD_GARBAGE
    final = h.wait_state("the goal", lambda st: st.goal_reached, timeout_s=60)
    assert final.mode == "HOVERING"
    assert final.beacons == 4
    for process in h.processes:
        assert process.poll() is None, "a process died of the garbage"
