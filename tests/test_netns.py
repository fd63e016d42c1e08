"""A mission across network namespaces, and the drone's link cut for 5 s.

The ground station (recorder, a Zenoh router), the drone and each of two beacon groups
run in their own network namespace, linked by veth pairs through a bridge namespace
(tests/netns_harness.py); drone and beacons are clients of the recorder's router at
``tcp/10.203.<n>.1``, with the lossy-link lease and reconnect settings of deploy/. During
the mission the drone's port on the bridge goes down for 5 s: the drone must hold its
horizontal position once its newest RSSI is older than the stale limit, move again soon
after the link returns, and still reach its goal. Skipped unless root with ``ip``.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
from mcap.reader import make_reader

from groundstation.recording.topics import LivelinessChange
from groundstation.secure import Device, client_config, devices, make_certs, write_secure_profile
from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.messages import DroneState, RssiSample, decode
from shared.scenario import load_scenario
from shared.session import ZenohOptions
from tests.mission_harness import wait_for
from tests.netns_harness import (
    CLIENT_RETRY,
    INTRUDER_MARK,
    LOSSY_LINK,
    LineReader,
    Netns,
    unavailable,
)

pytestmark = pytest.mark.timeout(150)

MISSION = "netns"
PORT = 7447
TIME_SCALE = 2.0
CUT_S = 5.0  # wall seconds: 10 s of mission time, far beyond the 1 s stale limit
STALE_LIMIT_S = 1.0
GROUPS = {"bcn1": ("b01", "b02"), "bcn2": ("b03", "b04")}
"""Beacon groups, each a process in its own namespace."""
BEACONS = tuple(b for group in GROUPS.values() for b in group)
REOPEN_AFTER = ["--reopen-after", "5"]
"""The recorder opens its session anew 5 s after it last heard the relay: Zenoh's own
reconnect did not bring it back after the cut in 2 of about 30 runs."""

SCENARIO = f"""
[mission]
name = "{MISSION}"
duration_s = 600.0
seed = 3
dt_s = 0.1

[drone]
start = [0.0, 0.0]

[radio]
shadowing_sigma_db = 0.0
rate_hz = 10.0

[safety]
stale_limit_s = {STALE_LIMIT_S}

[targets]
count = {len(BEACONS)}
area = [6.0, 6.0, 26.0, 26.0]
"""


@pytest.fixture
def netns(tmp_path: Path) -> Iterator[Netns]:
    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)
    n = Netns(tmp_path)
    try:
        try:
            n.open()
        except RuntimeError as exc:
            pytest.skip(f"cannot make network namespaces here: {exc}")
        yield n
    finally:
        n.close()


def states_of(reader: LineReader) -> list[DroneState]:
    return [decode(DroneState, line.encode()) for line in reader.snapshot() if line]


def wait_for_goal(n: Netns, live: LineReader, what: str, timeout_s: float) -> DroneState:
    """The first state with the goal reached the ground station's watcher heard; on a
    timeout, what it last heard and what the drone and the watcher logged, so a failure
    tells a drone that never got there from a ground station that stopped hearing it."""
    try:
        return wait_for(what, lambda: [s for s in states_of(live) if s.goal_reached], timeout_s)[0]
    except AssertionError as exc:
        states = states_of(live)
        last = (
            "nothing"
            if not states
            else (f"{len(states)} states, the last seq {states[-1].seq} {states[-1].mode}")
        )
        tail = "\n".join(n.log("drone").splitlines()[-15:])
        raise AssertionError(
            f"{exc}; the watcher heard {last}; its log: {n.log('watcher')[-600:]!r};"
            f" the drone's log ends:\n{tail}"
        ) from None


def read_recording(path: Path) -> tuple[dict[str, list[bytes]], dict[str, str]]:
    """Every message by topic, and what the recorder counted as dropped (its metadata)."""
    topics: dict[str, list[bytes]] = {}
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for _, channel, message in reader.iter_messages():
            topics.setdefault(channel.topic, []).append(message.data)
        dropped = [dict(m.metadata) for m in reader.iter_metadata() if m.name == "recorder"]
    assert len(dropped) == 1, "no recorder metadata: not a clean stop"
    return topics, dropped[0]


def spawn_recorder(
    n: Netns, mcap_path: Path, scenario: Path, clock: MissionClock, zenoh: list[str]
) -> subprocess.Popen[bytes]:
    """The ground station's recorder of the mission, in the gs namespace."""
    return n.spawn(
        "gs",
        "groundstation",
        [
            "record",
            *("--mission", MISSION, "--out", str(mcap_path), "--scenario", str(scenario)),
            *zenoh,
            *clock.to_argv(),
        ],
        name="recorder",
    )


def spawn_watcher(n: Netns, zenoh: list[str]) -> LineReader:
    """The ground station's live view of the drone's states, in the gs namespace."""
    watcher = n.spawn(
        "gs",
        "tests.netns_harness",
        ["watch", "--mission", MISSION, *zenoh],
        name="watcher",
        stdout_pipe=True,
    )
    return LineReader(watcher)


def test_mission_across_namespaces_survives_a_5_s_link_cut(netns: Netns, tmp_path: Path) -> None:
    n = netns
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    endpoint = f"tcp/{n.addresses['gs']}:{PORT}"
    clock = MissionClock.starting_in(4.0, TIME_SCALE)
    mcap_path = tmp_path / f"{MISSION}.mcap"
    t0 = time.monotonic()

    recorder = spawn_recorder(
        n, mcap_path, scenario, clock, [*("--mode", "router", "--listen", endpoint), *LOSSY_LINK]
    )
    client = ["--mode", "client", "--connect", endpoint, *LOSSY_LINK, *CLIENT_RETRY]
    wait_for("the recorder's router", lambda: mcap_path.exists() or recorder.poll(), 15)
    assert recorder.poll() is None, n.log("recorder")
    live = spawn_watcher(n, ["--connect", endpoint])
    common = ["--scenario", str(scenario), *clock.to_argv(), *client]
    for device, group in GROUPS.items():
        n.spawn(device, "beacon", ["--ids", ",".join(group), *common], name=device)
    n.spawn("drone", "drone", [*common, "--autostart"], name="drone")

    def moving() -> bool:
        s = states_of(live)
        return bool(s) and s[-1].mode == "NAVIGATING" and s[-1].speed_mps > 0.1

    wait_for("the drone navigating across namespaces", moving, 25)
    assert not states_of(live)[-1].goal_reached, "goal reached before the cut: no test"
    up_s = time.monotonic() - t0

    n.link("drone", up=False)
    cut_ns = clock.now_ns()
    time.sleep(CUT_S)
    n.link("drone", up=True)
    back_ns = clock.now_ns()

    goal = wait_for_goal(n, live, "the goal after the cut", 40)
    goal_s = time.monotonic() - t0
    assert goal.mode == "HOVERING"
    n.stop_all(last=recorder)
    assert recorder.returncode == 0, n.log("recorder")

    topics, dropped = read_recording(mcap_path)
    assert dropped == {}, f"the recorder dropped samples: {dropped}"
    states = [decode(DroneState, d) for d in topics[keys.drone_state(MISSION, "d1")]]
    states.sort(key=lambda s: s.seq)
    assert any(s.goal_reached and s.mode == "HOVERING" for s in states)
    for b in BEACONS:
        assert topics[keys.beacon_rssi(MISSION, b)], f"no RSSI of {b} recorded"

    stale_limit_ns = round(STALE_LIMIT_S * NS_PER_S)
    before = [s for s in states if s.stamp_ns <= cut_ns]
    during = [s for s in states if cut_ns + stale_limit_ns * 1.5 < s.stamp_ns <= back_ns]
    after = [s for s in states if s.stamp_ns > back_ns]
    assert before and after
    stale_before = before[-1].dropped.get("tick/stale", 0)
    stale_after = after[-1].dropped.get("tick/stale", 0)
    # The drone held while the link was down: ticks of stale RSSI counted, no motion.
    assert stale_after - stale_before >= (back_ns - cut_ns - 2 * stale_limit_ns) / 1e8 * 0.5
    assert all(s.speed_mps == 0.0 for s in during)
    # Held: from the last state before the cut to the first after it, no farther than the
    # drone can fly in the stale limit (plus two control periods of slack).
    v_max = load_scenario(scenario).drone.v_max
    (x0, y0, _), (x1, y1, _) = before[-1].position, after[0].position
    moved_m = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
    assert moved_m <= v_max * (STALE_LIMIT_S + 0.2) + 1e-6, f"flew {moved_m:.2f} m while cut"
    moved = next(s for s in after if s.speed_mps > 0.0)
    resume_s = (moved.stamp_ns - back_ns) / NS_PER_S
    # Within 1 s of mission time, plus one reconnect retry period (0.5 s wall) at most.
    assert resume_s <= 1.0 + 0.5 * TIME_SCALE, f"moving again only {resume_s:.2f} s after"
    assert moved.mode == "NAVIGATING"
    lost = states[-1].seq - states[0].seq + 1 - len(states)
    print(
        f"netns: up {up_s:.1f} s, goal at {goal_s:.1f} s wall; cut {CUT_S} s wall ="
        f" {(back_ns - cut_ns) / NS_PER_S:.1f} s mission; stale ticks"
        f" {stale_after - stale_before}; moving again {resume_s:.2f} s mission after link-up;"
        f" {len(during)} states recorded while stale; {lost} DroneState lost of"
        f" {states[-1].seq - states[0].seq + 1}; {moved_m:.2f} m flown across the cut"
    )


RELAY_BACKHAUL_CUT_S = 5.0
"""Longer than the 3 s lease: both ends drop the session and make a new one. Measured
(zenoh 1.10.2, TLS + access control): for about 1.5 s after the link returns the
recorder gets samples under wrong keys — another of its own key expressions as the
prefix, ``…/alive/beacon/b01/rssi`` — until the session settles; it drops and counts them
(``unknown-key``). deploy/README.md has the figures."""
SETTLE_AFTER_CUT_S = 3.0
"""Wait this long after the backhaul returns before the intruder starts, so that the
recording would show whatever of it got through."""
GOAL_SETTLE_S = 3.0
"""Wall seconds the secure relay mission flies on after the goal before it is stopped."""


def test_secure_relay_mission_keeps_flying_through_a_backhaul_cut_and_rejects_intruders(
    netns: Netns, tmp_path: Path
) -> None:
    """Topology (c) under the secure profile: the drone device runs the router
    (``drone.relay``, TLS + mTLS + access control); every beacon is its own process with
    its own certificate, two groups in two namespaces; the ground station is a client over
    the backhaul. An intruder with beacon b03's certificate forges b01's RSSI and asks the
    drone to abort, and a device with another CA's certificate tries to connect: nothing of
    theirs gets in. The backhaul is cut for 5 s: the control loop (beacons → drone) never
    crosses it, so the drone flies on and reaches its goal."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    n = netns
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    endpoint = f"tls/{n.addresses['drone']}:{PORT}"
    host = n.addresses["drone"]
    certs = make_certs(tmp_path / "certs", devices("d1", BEACONS), host=host)
    rogue = make_certs(tmp_path / "rogue", [Device("beacon", "b01")], host=host)
    configs = tmp_path / "zenoh"
    write_secure_profile(
        configs, certs, mission=MISSION, drone="d1", beacons=BEACONS, endpoint=endpoint, relay=True
    )
    rogue_config = client_config(rogue, Device("beacon", "b01"), endpoint)
    rogue_config["transport"]["link"]["tls"]["root_ca_certificate"] = str(certs / "ca.pem")
    rogue_file = tmp_path / "rogue.json5"
    rogue_file.write_text(json.dumps(rogue_config), encoding="utf-8")

    def config_of(device: Device) -> list[str]:
        return ["--zenoh-config", str(configs / f"{device.cn}.json5")]

    clock = MissionClock.starting_in(6.0, TIME_SCALE)
    mcap_path = tmp_path / f"{MISSION}.mcap"
    t0 = time.monotonic()
    relay = n.spawn(
        "drone", "drone.relay", ["--zenoh-config", str(configs / "router.json5")], name="relay"
    )
    # Clients fail at once when nothing listens yet: wait for the relay's "up".
    wait_for("the relay", lambda: " up" in n.log("relay") or relay.poll() is not None, 15)
    assert relay.poll() is None, n.log("relay")
    gs = config_of(Device("groundstation", "gs"))
    recorder = spawn_recorder(n, mcap_path, scenario, clock, [*gs, *REOPEN_AFTER])
    live = spawn_watcher(n, gs)
    common = ["--scenario", str(scenario), *clock.to_argv()]
    for device, group in GROUPS.items():
        for b in group:  # one certificate, so one process, per beacon
            n.spawn(
                device, "beacon", ["--ids", b, *common, *config_of(Device("beacon", b))], name=b
            )
    drone_cn = Device("drone", "d1")
    n.spawn("drone", "drone", [*common, *config_of(drone_cn), "--autostart"], name="drone")

    def moving() -> bool:
        s = states_of(live)
        return bool(s) and s[-1].mode == "NAVIGATING" and s[-1].speed_mps > 0.1

    wait_for("the drone navigating behind its relay", moving, 30)
    up_s = time.monotonic() - t0
    n.link("gs", up=False)
    cut_ns = clock.now_ns()
    time.sleep(RELAY_BACKHAUL_CUT_S)
    n.link("gs", up=True)
    back_ns = clock.now_ns()
    time.sleep(SETTLE_AFTER_CUT_S)
    assert not states_of(live)[-1].goal_reached, "goal reached before the intruder: no test"

    intruder = n.spawn(
        "bcn2",
        "tests.netns_harness",
        [
            "intrude",
            *("--mission", MISSION, "--as-beacon", "b03", "--victim", "b01"),
            *("--rogue-config", str(rogue_file)),
            *config_of(Device("beacon", "b03")),
        ],
        name="intruder",
        stdout_pipe=True,
    )
    intruded = LineReader(intruder)
    intrude_ns = clock.now_ns()

    wait_for("the intruder's report", lambda: intruded.snapshot(), 30)
    goal = wait_for_goal(n, live, "the goal behind the relay", 60)
    goal_s = time.monotonic() - t0
    assert goal.mode == "HOVERING", "an intruder's abort was obeyed"
    report = json.loads(intruded.snapshot()[0])
    assert report["rogue_connected"] is False, "a certificate of another CA got in"
    assert report["replies"] == 0, "the drone answered a beacon's command"
    assert report["heard_truth"] > 0, "control: the intruder's session did not work at all"
    # The recorder may be opening its session anew when the goal comes (its supervisor
    # reopens after 10 s without a router or peer, then asks the caches for what it
    # missed): stopped at once, it had not yet taken in the goal's states in 1 of 3
    # full-suite runs. The hovering drone keeps publishing them meanwhile.
    time.sleep(GOAL_SETTLE_S)
    n.stop_all(last=recorder)
    assert recorder.returncode == 0, n.log("recorder")

    topics, dropped = read_recording(mcap_path)
    # See RELAY_BACKHAUL_CUT_S: right after the backhaul returns, samples under wrong keys
    # are dropped and counted, never recorded under a wrong topic.
    assert set(dropped) <= {"unknown-key"}, dropped
    states = sorted(
        (decode(DroneState, d) for d in topics[keys.drone_state(MISSION, "d1")]),
        key=lambda s: s.seq,
    )
    assert any(s.stamp_ns > back_ns for s in states) or recorder_back(topics, cut_ns), (
        "the recorder's session never came back after the cut"
    )
    assert any(s.goal_reached and s.mode == "HOVERING" for s in states), (
        f"no goal state recorded: the last of {len(states)} at"
        f" {states[-1].stamp_ns / NS_PER_S if states else math.nan:.2f} s, the goal seen live at"
        f" {goal.stamp_ns / NS_PER_S:.2f} s (mission time); recorder:\n{n.log('recorder')}"
    )
    assert all(s.mode != "ABORTED" for s in states)
    for b in BEACONS:
        assert topics[keys.beacon_rssi(MISSION, b)], f"no RSSI of {b} recorded"
    forged = [
        d
        for d in topics[keys.beacon_rssi(MISSION, "b01")]
        if decode(RssiSample, d).rssi_dbm == INTRUDER_MARK
    ]
    assert forged == [], f"{len(forged)} forged samples of b01 got through the relay"
    # The recording was whole again while the intruder ran: it would show a forged sample.
    assert any(intrude_ns <= s.stamp_ns for s in states)
    b02 = [decode(RssiSample, d) for d in topics[keys.beacon_rssi(MISSION, "b02")]]
    assert any(r.stamp_ns >= intrude_ns for r in b02)

    # The backhaul cut did not stop the drone: no stale ticks across it, and it flew on.
    before = [s for s in states if s.stamp_ns <= cut_ns]
    after = [s for s in states if s.stamp_ns > back_ns]
    assert before and after
    assert after[0].dropped.get("tick/stale", 0) == before[-1].dropped.get("tick/stale", 0)
    (x0, y0, _), (x1, y1, _) = before[-1].position, after[0].position
    flown_m = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
    gap_s = (after[0].stamp_ns - before[-1].stamp_ns) / NS_PER_S
    assert flown_m > 0.5, f"only {flown_m:.2f} m flown in {gap_s:.1f} s of backhaul cut"
    missing = after[0].seq - before[-1].seq - 1
    lost = sorted(set(range(states[0].seq, states[-1].seq + 1)) - {s.seq for s in states})
    rssi_lost = {
        b: rssi_missing([decode(RssiSample, d) for d in topics[keys.beacon_rssi(MISSION, b)]])
        for b in BEACONS
    }
    print(f"secure relay: {len(lost)} DroneStates and RSSI {rssi_lost} missing in the end")
    print(
        f"secure relay: up {up_s:.1f} s, goal at {goal_s:.1f} s wall; backhaul cut"
        f" {RELAY_BACKHAUL_CUT_S} s wall: {flown_m:.2f} m flown across it, {missing} DroneStates"
        f" not recorded ({gap_s:.1f} s mission); recorder dropped {dropped}; intruder {report}"
    )


def recording_or_exited(n: Netns, recorder: subprocess.Popen[bytes]) -> str | None:
    if recorder.poll() is not None:
        return "exited"
    return "recording" if "recording rangecover/" in n.log("recorder") else None


def reachable(n: Netns, device: str, address: str) -> bool:
    """A TCP connection from ``device``'s namespace to ``address``:``PORT`` is accepted."""
    probe = f"import socket; socket.create_connection(({address!r}, {PORT}), 1).close()"
    run = ["ip", "netns", "exec", n.names[device], sys.executable, "-c", probe]
    return subprocess.run(run, capture_output=True, check=False).returncode == 0


def rssi_missing(rssi: list[RssiSample]) -> int:
    """Sequence numbers of one beacon (one session) missing between its first and last."""
    seqs = {r.seq for r in rssi}
    return max(seqs) - min(seqs) + 1 - len(seqs) if seqs else 0


def recorder_back(topics: dict[str, list[bytes]], after_ns: int) -> bool:
    """Whether the recorder saw its own liveliness token come back after ``after_ns``:
    its session reconnected."""
    own = topics.get(keys.alive(MISSION, "recorder", "recorder"), [])
    changes = [msgspec.json.decode(d, type=LivelinessChange) for d in own]
    return any(c.alive and c.stamp_ns > after_ns for c in changes)


def test_plain_relay_backhaul_cut_the_recording_resumes(netns: Netns, tmp_path: Path) -> None:
    """Topology (c) without TLS: the drone device's router (``drone.relay``, lossy-link
    profile) serves the beacons; the ground station (recorder, watcher) is a client over
    the backhaul, which is cut for 5 s — longer than the 3 s lease, so both ends drop the
    session. The mission reaches its goal, the ground station hears the drone again soon
    after the link returns, and the recording has every DroneState of the mission: those
    of the cut come from the drone's publisher cache (zenoh-ext) once the link is back.
    Printed, not asserted: stale ticks across the cut (the relay may hold up forwarding
    to the drone while it gives up the dead session)."""
    n = netns
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    endpoint = f"tcp/{n.addresses['drone']}:{PORT}"
    clock = MissionClock.starting_in(6.0, TIME_SCALE)
    mcap_path = tmp_path / f"{MISSION}.mcap"
    relay = n.spawn("drone", "drone.relay", ["--listen", endpoint, *LOSSY_LINK], name="relay")
    wait_for("the relay", lambda: " up" in n.log("relay") or relay.poll() is not None, 15)
    assert relay.poll() is None, n.log("relay")
    client = ["--mode", "client", "--connect", endpoint, *LOSSY_LINK, *CLIENT_RETRY]
    recorder = spawn_recorder(n, mcap_path, scenario, clock, [*client, *REOPEN_AFTER])
    live = spawn_watcher(n, client)
    common = ["--scenario", str(scenario), *clock.to_argv(), *client]
    for device, group in GROUPS.items():
        n.spawn(device, "beacon", ["--ids", ",".join(group), *common], name=device)
    n.spawn("drone", "drone", [*common, "--autostart"], name="drone")

    def moving() -> bool:
        s = states_of(live)
        return bool(s) and s[-1].mode == "NAVIGATING" and s[-1].speed_mps > 0.1

    wait_for("the drone navigating behind its relay", moving, 30)
    n.link("gs", up=False)
    cut_ns = clock.now_ns()
    time.sleep(RELAY_BACKHAUL_CUT_S)
    n.link("gs", up=True)
    back_ns = clock.now_ns()
    back_wall = time.monotonic()
    heard = wait_for(
        "the drone heard again after the cut",
        lambda: [s for s in states_of(live) if s.stamp_ns > back_ns],
        30,
    )[0]
    heard_s = time.monotonic() - back_wall
    # Both ends dropped the session (lease 3 s); the client retries every 0.5 s at most.
    # Without the profile's bounded wait on a full queue the relay kept the dead session
    # for seconds and refused the new one (MAX_LINKS): 1.6-7 s measured.
    assert heard_s <= 2.0, f"the ground station heard the drone only {heard_s:.1f} s after"
    goal = wait_for_goal(n, live, "the goal behind the relay", 60)
    assert goal.mode == "HOVERING"
    n.stop_all(last=recorder)
    assert recorder.returncode == 0, n.log("recorder")

    topics, dropped = read_recording(mcap_path)
    states = sorted(
        (decode(DroneState, d) for d in topics[keys.drone_state(MISSION, "d1")]),
        key=lambda s: s.seq,
    )
    before = [s for s in states if s.stamp_ns <= cut_ns]
    after = [s for s in states if s.stamp_ns > back_ns]
    assert before, "nothing recorded before the cut"
    assert after, f"nothing recorded after the cut (the watcher heard state {heard.seq})"
    assert dropped == {}, f"the recorder dropped samples: {dropped}"
    # The drone's cached publishers: what the recorder missed while cut off it fetched
    # from the drone's cache after the link came back, so no DroneState is missing.
    missing = sorted(set(range(states[0].seq, states[-1].seq + 1)) - {s.seq for s in states})
    assert not missing, f"{len(missing)} DroneStates not recovered: {missing[:3]}…{missing[-3:]}"
    recorded_s = (after[0].stamp_ns - back_ns) / NS_PER_S / TIME_SCALE
    stale = after[0].dropped.get("tick/stale", 0) - before[-1].dropped.get("tick/stale", 0)
    for b in BEACONS:
        rssi = [decode(RssiSample, d) for d in topics[keys.beacon_rssi(MISSION, b)]]
        assert any(r.stamp_ns > back_ns for r in rssi), f"no RSSI of {b} recorded after the cut"
        # The beacons' cached publishers: their RSSI of the cut is fetched likewise.
        assert rssi_missing(rssi) == 0, f"{rssi_missing(rssi)} RSSI samples of {b} missing"
    print(
        f"plain relay: backhaul cut {RELAY_BACKHAUL_CUT_S} s wall; watcher heard the drone"
        f" {heard_s:.2f} s wall after link-up (state {heard.seq}); first state recorded"
        f" after link-up stamped {recorded_s:.2f} s wall after it; stale ticks across the"
        f" cut {stale};"
        f" {len(states)} DroneStates recorded of {states[-1].seq - states[0].seq + 1};"
        f" recorder dropped {dropped}"
    )


def test_the_recorder_opens_its_session_anew_when_zenoh_does_not_reconnect(
    netns: Netns, tmp_path: Path
) -> None:
    """The recorder is a client of the drone device's relay over the backhaul, with
    Zenoh's own reconnect pushed out to 10 minutes: after a 5 s cut (past the 3 s lease)
    only the recorder's supervisor brings the session back (``--reopen-after 1.5``). The
    recording goes on in the same file, and the DroneStates of the cut come from the
    drone's cache (the new session asks the caches for what followed the last sample
    recorded): none missing, none twice."""
    n = netns
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    endpoint = f"tcp/{n.addresses['drone']}:{PORT}"
    clock = MissionClock.starting_in(3.0, TIME_SCALE)
    mcap_path = tmp_path / f"{MISSION}.mcap"
    relay = n.spawn("drone", "drone.relay", ["--listen", endpoint, *LOSSY_LINK], name="relay")
    wait_for("the relay", lambda: " up" in n.log("relay") or relay.poll() is not None, 15)
    assert relay.poll() is None, n.log("relay")
    # The first connect is tried once only (below): wait until the link carries it.
    wait_for("the backhaul", lambda: reachable(n, "gs", n.addresses["drone"]), 15)
    client = ["--mode", "client", "--connect", endpoint, *LOSSY_LINK]
    # Zenoh's own reconnect: one try 1 s after the session drops (the link is still
    # down), the next a minute later.
    never_retry = {"period_init_ms": 1000, "period_max_ms": 600_000, "period_increase_factor": 60}
    lazy = ZenohOptions(extra={"connect/retry": never_retry}).to_argv()
    for _ in range(3):  # its first connect (tried once) fails now and then here
        recorder = spawn_recorder(
            n, mcap_path, scenario, clock, [*client, *lazy, "--reopen-after", "1.5"]
        )
        up = wait_for("the recorder", lambda r=recorder: recording_or_exited(n, r), 15)
        if up == "recording":
            break
    assert recorder.poll() is None, n.log("recorder")
    common = ["--scenario", str(scenario), *clock.to_argv(), *client, *CLIENT_RETRY]
    drone = n.spawn("drone", "drone", [*common, "--autostart"], name="drone")
    live = spawn_watcher(n, [*client, *CLIENT_RETRY])
    wait_for("the drone heard at the ground station", lambda: len(states_of(live)) > 10, 30)
    time.sleep(1.0)
    n.link("gs", up=False)
    cut_ns = clock.now_ns()
    time.sleep(CUT_S)
    n.link("gs", up=True)
    back_ns = clock.now_ns()
    wait_for("the recorder's new session", lambda: "opened anew" in n.log("recorder"), 20)
    time.sleep(2.0)
    n.stop(drone)
    n.stop(recorder)  # before the relay: it would open its session anew without one
    assert recorder.returncode == 0, n.log("recorder")

    topics, dropped = read_recording(mcap_path)
    assert dropped == {}, dropped
    seqs = [decode(DroneState, d).seq for d in topics[keys.drone_state(MISSION, "d1")]]
    stamps = [decode(DroneState, d).stamp_ns for d in topics[keys.drone_state(MISSION, "d1")]]
    assert min(stamps) < cut_ns, "nothing recorded before the cut"
    assert max(stamps) > back_ns, "nothing recorded after the cut"
    assert len(seqs) == len(set(seqs)), "a DroneState recorded twice"
    missing = sorted(set(range(min(seqs), max(seqs) + 1)) - set(seqs))
    assert not missing, f"{len(missing)} DroneStates missing: {missing[:3]}…{missing[-3:]}"
    print(f"recorder reopened: {len(seqs)} DroneStates recorded, none missing")
    print(n.log("recorder")[-300:])
