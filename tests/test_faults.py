"""Faults during a mission of real processes on loopback Zenoh:

- a beacon frozen with SIGSTOP: its liveliness token drops after the (short) lease, the
  drone forgets it within 2 s, and the mission reaches its goal with the others;
- the recorder SIGKILLed and restarted on a new file: the old file recovers, the new one
  asks the beacons' caches for their history, and the two files together miss none of
  any beacon's RSSI (by the beacons' seq numbers); the mission reaches its goal;
- the drone SIGKILLed and restarted with ``--resume``: it starts from the vehicle's last
  pose (the recorder answers a ``get`` on ``truth/drone/<id>`` with the newest truth it
  recorded), not from the scenario's start, and the mission reaches its goal.

Every child runs in its own process group (tests.mission_harness) and is stopped in
teardown; a frozen one is continued first, so that it can close its session.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from groundstation.analysis.load import load_mission
from groundstation.analysis.metrics import beacon_stats
from groundstation.cli import main as cli_main
from shared import keys
from shared.messages import DroneState, decode
from tests.mission_harness import Harness, write_scenario

pytestmark = pytest.mark.timeout(120)

LEASE_MS = 1000
KEEP_ALIVE = 4
"""Keep-alives sent per lease (Zenoh's default ratio): one every 250 ms."""
LEASE = {"transport/link/tx/lease": LEASE_MS, "transport/link/tx/keep_alive": KEEP_ALIVE}
LEASE_ARGV = [arg for k, v in LEASE.items() for arg in ("--zenoh-set", f"{k}={v}")]
BEACONS = ("b01", "b02", "b03", "b04")
TIME_SCALE = 2.0


class FaultHarness(Harness):
    """The mission harness with the short lease on its hub session too (a lease is
    watched on both ends of a link), and every DroneState kept in order."""

    def __init__(self, tmp_path: Path, mission: str, *, time_scale: float = 1.0) -> None:
        super().__init__(
            tmp_path,
            mission,
            time_scale=time_scale,
            zenoh_extra=dict(LEASE),
            states=zenoh.handlers.FifoChannel(1 << 16),
        )
        self.states: list[DroneState] = []

    def refresh(self) -> None:
        self._refresh_alive()
        while (sample := self._states.try_recv()) is not None:
            self.state = decode(DroneState, sample.payload.to_bytes())
            self.states.append(self.state)

    def close(self) -> None:
        for process in self.processes:  # a frozen child cannot stop: continue it first
            if process.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGCONT)
        super().close()


@pytest.fixture
def harness(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[FaultHarness]:
    name = request.node.name.replace("test_", "")[:30].replace("_", "-")
    h = FaultHarness(tmp_path, name, time_scale=TIME_SCALE)
    try:
        yield h
    finally:
        h.close()


def scenario(h: Harness) -> str:
    path = write_scenario(h.tmp_path / "s.toml", name=h.mission, count=len(BEACONS), duration=600)
    return str(path)


def record(h: Harness, s: str, out: Path, name: str) -> subprocess.Popen[bytes]:
    return h.spawn(
        "groundstation",
        "record",
        "--mission",
        h.mission,
        "--out",
        str(out),
        "--scenario",
        s,
        *LEASE_ARGV,
        name=name,
    )


def distance(a: DroneState, b: DroneState) -> float:
    return math.dist(a.position, b.position)


def test_frozen_beacon_is_lost_within_2_s_and_the_mission_goes_on(harness: FaultHarness) -> None:
    h = harness
    s = scenario(h)
    h.spawn("drone", "--scenario", s, "--autostart", *LEASE_ARGV, name="drone")
    beacons = {
        b: h.spawn("beacon", "--scenario", s, "--id", b, *LEASE_ARGV, name=b) for b in BEACONS
    }
    h.wait_alive("beacon", BEACONS)
    h.wait_state("the drone hearing every beacon", lambda st: st.beacons == len(BEACONS), 30)
    assert not h.state or not h.state.goal_reached, "goal before the fault: no test"

    os.killpg(beacons["b01"].pid, signal.SIGSTOP)
    frozen_ns = h.clock.now_ns()
    frozen_wall = time.monotonic()
    lost = h.wait_state("the drone forgetting b01", lambda st: st.beacons == 3, timeout_s=10)
    noticed_wall_s = (lost.stamp_ns - frozen_ns) / 1e9 / TIME_SCALE
    print(
        f"\nfaults: frozen beacon forgotten {noticed_wall_s:.2f} s (wall) after SIGSTOP"
        f" (lease {LEASE_MS} ms); test saw it after {time.monotonic() - frozen_wall:.2f} s"
    )
    assert noticed_wall_s <= 2.0
    assert lost.mode == "NAVIGATING"

    final = h.wait_state("the goal with 3 beacons", lambda st: st.goal_reached, timeout_s=40)
    assert final.beacons == 3 and final.mode == "HOVERING"
    assert beacons["b01"].poll() is None  # still frozen, not dead
    os.killpg(beacons["b01"].pid, signal.SIGCONT)


def test_recorder_killed_and_restarted(harness: FaultHarness) -> None:
    h = harness
    s = scenario(h)
    first, second = h.tmp_path / "first.mcap", h.tmp_path / "second.mcap"
    killed = record(h, s, first, "rec1")
    h.wait_alive("recorder", ["recorder"])
    h.spawn("beacon", "--scenario", s, "--all", *LEASE_ARGV, name="beacons")
    h.spawn("drone", "--scenario", s, "--autostart", *LEASE_ARGV, name="drone")
    h.wait_state("the drone hearing every beacon", lambda st: st.beacons == len(BEACONS), 30)
    time.sleep(1.5)  # record a while
    h.refresh()
    assert h.state is not None and not h.state.goal_reached, "goal before the fault: no test"

    os.killpg(killed.pid, signal.SIGKILL)
    killed.wait(10)
    h.wait_gone("recorder", "recorder")
    restarted = record(h, s, second, "rec2")
    h.wait_alive("recorder", ["recorder"])
    final = h.wait_state("the goal", lambda st: st.goal_reached, timeout_s=40)
    assert final.mode == "HOVERING"
    time.sleep(0.5)  # some more RSSI after the goal
    os.killpg(restarted.pid, signal.SIGINT)
    assert restarted.wait(30) == 0, h.log("rec2")

    recovered = h.tmp_path / "recovered.mcap"
    assert cli_main(["recover", str(first), str(recovered)]) == 0
    old, new = load_mission(recovered), load_mission(second)
    old_stats, new_stats = beacon_stats(old), beacon_stats(new)
    assert old_stats["count"] == len(BEACONS) and old_stats["lost"] == 0, old_stats
    assert new_stats["count"] == len(BEACONS) and new_stats["lost"] == 0, new_stats
    assert set(new.beacons) == set(BEACONS)
    missing = {}
    for b in BEACONS:
        before, after = np.asarray(old.beacons[b].seq), np.asarray(new.beacons[b].seq)
        assert len(before) and len(after)
        # The new recorder asked the caches for their history: it reaches back over the
        # old file's end, and the two files together miss nothing.
        assert after.min() <= before.max() + 1
        both = set(before.tolist()) | set(after.tolist())
        missing[b] = max(both) - min(both) + 1 - len(both)
    total = sum(missing.values())
    print(
        f"\nfaults: recorder kill/restart: {total} RSSI samples missing between the files"
        f" ({missing}); old file {old_stats['received']}, new file {new_stats['received']}"
    )
    assert total == 0, missing


def test_drone_killed_and_restarted_resumes_from_the_vehicle(harness: FaultHarness) -> None:
    h = harness
    s = scenario(h)
    record(h, s, h.tmp_path / "rec.mcap", "rec")
    h.wait_alive("recorder", ["recorder"])
    h.spawn("beacon", "--scenario", s, "--all", *LEASE_ARGV, name="beacons")
    drone = h.spawn("drone", "--scenario", s, "--autostart", *LEASE_ARGV, name="drone")
    h.wait_state("the drone hearing every beacon", lambda st: st.beacons == len(BEACONS), 30)
    start = h.states[0]
    h.wait_state("the drone 1 m from its start", lambda st: distance(st, start) > 1.0, 30)

    os.killpg(drone.pid, signal.SIGKILL)
    drone.wait(10)
    h.wait_gone("drone", "d1")
    time.sleep(0.2)
    h.refresh()
    last = h.states[-1]
    assert not last.goal_reached, "goal before the fault: no test"
    before = len(h.states)
    replies = list(h.session.get(keys.truth_drone(h.mission, "d1"), timeout=2))
    assert len(replies) == 1 and replies[0].ok is not None, "the recorder holds no truth"

    h.spawn("drone", "--scenario", s, "--autostart", "--resume", *LEASE_ARGV, name="drone2")
    h.wait_state("the restarted drone", lambda st: len(h.states) > before, 30)
    first = h.states[before]
    assert first.seq == 0  # the new process
    jump = distance(first, last)
    print(
        f"\nfaults: drone kill/restart: first state after restart {jump:.3f} m from the"
        f" last before the kill ({distance(last, start):.2f} m from the start);"
        f" {(first.stamp_ns - last.stamp_ns) / 1e9:.2f} s of mission time without state"
    )
    assert jump <= 0.5
    assert "resuming from Pose" in h.log("drone2")
    final = h.wait_state("the goal", lambda st: st.goal_reached, timeout_s=40)
    assert final.mode == "HOVERING"
