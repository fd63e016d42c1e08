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

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader

from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.messages import DroneState, decode
from shared.scenario import load_scenario
from tests.mission_harness import wait_for
from tests.netns_harness import CLIENT_RETRY, LOSSY_LINK, LineReader, Netns, unavailable

pytestmark = pytest.mark.timeout(120)

MISSION = "netns"
PORT = 7447
TIME_SCALE = 2.0
CUT_S = 5.0  # wall seconds: 10 s of mission time, far beyond the 1 s stale limit
STALE_LIMIT_S = 1.0
GROUPS = {"bcn1": ("b01", "b02"), "bcn2": ("b03", "b04")}
"""Beacon groups, each a process in its own namespace."""
BEACONS = tuple(b for group in GROUPS.values() for b in group)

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


def read_recording(path: Path) -> dict[str, list[bytes]]:
    topics: dict[str, list[bytes]] = {}
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            topics.setdefault(channel.topic, []).append(message.data)
    return topics


def test_mission_across_namespaces_survives_a_5_s_link_cut(netns: Netns, tmp_path: Path) -> None:
    n = netns
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    endpoint = f"tcp/{n.addresses['gs']}:{PORT}"
    clock = MissionClock.starting_in(4.0, TIME_SCALE)
    mcap_path = tmp_path / f"{MISSION}.mcap"
    t0 = time.monotonic()

    recorder = n.spawn(
        "gs",
        "groundstation",
        [
            "record",
            *("--mission", MISSION, "--out", str(mcap_path), "--scenario", str(scenario)),
            *("--mode", "router", "--listen", endpoint),
            *LOSSY_LINK,
            *clock.to_argv(),
        ],
        name="recorder",
    )
    client = ["--mode", "client", "--connect", endpoint, *LOSSY_LINK, *CLIENT_RETRY]
    wait_for("the recorder's router", lambda: mcap_path.exists() or recorder.poll(), 15)
    assert recorder.poll() is None, n.log("recorder")
    watcher = n.spawn(
        "gs",
        "tests.netns_harness",
        ["watch", "--mission", MISSION, "--connect", endpoint],
        name="watcher",
        stdout_pipe=True,
    )
    live = LineReader(watcher)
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

    goal = wait_for(
        "the goal after the cut", lambda: [s for s in states_of(live) if s.goal_reached], 40
    )[0]
    goal_s = time.monotonic() - t0
    assert goal.mode == "HOVERING"
    for p in list(n.processes):
        if p is not recorder:
            n.stop(p)
    n.stop(recorder)
    assert recorder.returncode == 0, n.log("recorder")

    topics = read_recording(mcap_path)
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
