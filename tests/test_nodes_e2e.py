"""The beacon and drone programs as real processes on real Zenoh (loopback).

A hub session in the test plays the launcher's part; every child connects to it.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from groundstation.command import send_command
from shared import keys
from shared.messages import DroneState, RssiSample, encode
from tests.mission_harness import Harness, write_scenario

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def harness(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Harness]:
    mission = request.node.name.replace("test_", "")[:40].replace("[", "-").replace("]", "")
    h = Harness(tmp_path, mission.replace("_", "-"))
    try:
        yield h
    finally:
        h.close()


def scenario(h: Harness, count: int = 4) -> str:
    path = write_scenario(h.tmp_path / "s.toml", name=h.mission, count=count, duration=600.0)
    return str(path)


def test_killed_beacon_is_forgotten_within_a_second_and_a_late_one_joins(harness: Harness) -> None:
    h = harness
    s = scenario(h, count=4)
    h.spawn("drone", "--scenario", s, "--autostart", name="drone")
    beacons = {
        b: h.spawn("beacon", "--scenario", s, "--id", b, name=b) for b in ("b01", "b02", "b03")
    }
    h.wait_alive("drone", ["d1"])
    h.wait_alive("beacon", beacons)
    h.wait_state("the drone hearing 3 beacons", lambda st: st.beacons == 3)

    os.killpg(beacons["b01"].pid, signal.SIGKILL)
    killed_ns = h.clock.now_ns()
    state = h.wait_state("the drone forgetting b01", lambda st: st.beacons == 2, timeout_s=5)
    assert state.stamp_ns - killed_ns <= 1_000_000_000, "noticed more than 1 s after the kill"
    assert state.mode == "NAVIGATING"
    later = h.wait_state(
        "the drone going on with 2 beacons", lambda st: st.stamp_ns > state.stamp_ns + 5e8
    )
    assert later.beacons == 2 and later.mode == "NAVIGATING"

    h.spawn("beacon", "--scenario", s, "--id", "b04", name="b04")
    joined = h.wait_state("the late beacon b04 joining", lambda st: st.beacons == 3)
    assert joined.dropped.get("rssi/lost", 0) == 0


def test_commands_answer_with_the_resulting_mode(harness: Harness) -> None:
    h = harness
    s = scenario(h, count=3)
    h.spawn("drone", "--scenario", s, name="drone")
    h.wait_alive("drone", ["d1"])
    m = h.mission

    def mode_after(name: str) -> tuple[bool, str, str | None]:
        reply = send_command(h.session, m, "d1", name)
        return reply.ok, reply.mode, reply.error

    assert mode_after("hold") == (False, "IDLE", "cannot hold in mode IDLE")
    assert mode_after("start")[:2] == (True, "NAVIGATING")
    assert mode_after("hold")[:2] == (True, "HOLDING")
    assert mode_after("resume")[:2] == (True, "NAVIGATING")
    ok, mode, error = mode_after("fly")
    assert (ok, mode) == (False, "NAVIGATING")
    assert error is not None and "fly" in error
    for known in ("start", "hold", "resume", "land", "abort"):
        assert known in error
    assert mode_after("land")[:2] == (True, "LANDING")
    landed = h.wait_state("the drone landing", lambda st: st.mode == "LANDED")
    assert landed.position[2] == pytest.approx(2.0)  # z_min_m

    # The command as a selector parameter, without a payload.
    replies = list(h.session.get(keys.drone_cmd(m, "d1") + "?abort", timeout=5))
    assert len(replies) == 1 and replies[0].ok is not None
    assert b'"mode":"ABORTED"' in replies[0].ok.payload.to_bytes()
    # A payload that is not a Command: an error reply that names the known commands.
    replies = list(h.session.get(keys.drone_cmd(m, "d1"), payload=b"{oops", timeout=5))
    assert len(replies) == 1 and replies[0].err is not None
    assert b"known: start, hold, resume, land, abort" in replies[0].err.payload.to_bytes()


BAD_PAYLOADS = {
    "not json": b"\x00\xffnot json",
    "NaN RSSI": b'{"beacon":"b1","seq":0,"stamp_ns":1,"rssi_dbm":NaN}',
    "infinite RSSI": b'{"beacon":"b1","seq":1,"stamp_ns":1,"rssi_dbm":1e999}',
    "negative stamp": b'{"beacon":"b1","seq":2,"stamp_ns":-5,"rssi_dbm":-50.0}',
    "another message type": encode(
        DroneState(
            drone="d1", seq=0, stamp_ns=0, position=(0, 0, 0), heading_rad=0, speed_mps=0, mode="X"
        )
    ),
}


def test_bad_input_on_the_wire_is_dropped_and_counted(harness: Harness) -> None:
    h = harness
    s = scenario(h, count=3)
    drone = h.spawn("drone", "--scenario", s, "--autostart", name="drone")
    h.wait_alive("drone", ["d1"])
    h.wait_state("a first state", lambda st: True)
    key = keys.beacon_rssi(h.mission, "b1")
    # b1's token makes it a member: its bad payloads are decoded (and refused).
    token = h.session.liveliness().declare_token(keys.alive(h.mission, "beacon", "b1"))
    admitted = 0

    def heard_b1(st: DroneState) -> bool:
        nonlocal admitted
        stamp = max(1, h.clock.now_ns())
        sample = RssiSample(beacon="b1", seq=1000 + admitted, stamp_ns=stamp, rssi_dbm=-50.0)
        h.session.put(key, encode(sample), timestamp=h.session.new_timestamp())
        admitted += 1
        return st.beacons == 1

    h.wait_state("b1 admitted (its token) and heard", heard_b1)
    for payload in BAD_PAYLOADS.values():
        h.session.put(key, payload)
    for _ in range(3):  # the same kind again: counted, not logged again
        h.session.put(key, BAD_PAYLOADS["not json"])
    mismatched = RssiSample(beacon="b2", seq=0, stamp_ns=1, rssi_dbm=-50.0)
    h.session.put(key, encode(mismatched))

    state = h.wait_state(
        "the drops to be counted",
        lambda st: (
            st.dropped.get("rssi/decode", 0) >= len(BAD_PAYLOADS) + 3
            and st.dropped.get("rssi/mismatch", 0) >= 1
        ),
    )
    assert state.dropped["rssi/decode"] == len(BAD_PAYLOADS) + 3
    later = h.wait_state("the loop going on", lambda st: st.seq > state.seq + 5)
    assert later.mode == "NAVIGATING"
    assert drone.poll() is None
    log = h.log("drone")
    assert log.count("(rssi/decode)") == 1
    assert "Traceback" not in log
    token.undeclare()
