"""The crash bound in a running mission: real beacon, drone and recorder processes over
Zenoh. Two recorders record the same mission; one is SIGKILLed, the other stopped
cleanly. After ``recover``, the messages the killed one lost, counted from the
beacons' seq numbers, fit the stated bound (what the beacons published in the last
``flush_interval_s`` = 0.5 s before the kill, plus a scheduling slack); the clean one
lost none.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from groundstation.analysis.load import MissionData, load_mission
from groundstation.analysis.metrics import beacon_stats
from groundstation.cli import main as cli_main
from groundstation.recording.writer import DEFAULT_FLUSH_INTERVAL_S
from tests.mission_harness import Harness, write_scenario

pytestmark = pytest.mark.timeout(180)

BEACONS = 6
RATE_HZ = 10.0
SLACK_S = 0.5
"""Scheduling slack on a busy 2-core machine, on top of the flush interval."""


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    h = Harness(tmp_path, "crash")
    try:
        yield h
    finally:
        h.close()


def tail_loss(data: MissionData, until_s: float) -> dict[str, int]:
    """Per beacon: samples stamped at or before ``until_s`` that are not in ``data``."""
    lost = {}
    for ident, series in data.beacons.items():
        seq = np.asarray(series.seq)
        t = np.asarray(series.rssi_t)
        if not len(seq):
            continue
        last = int(np.argmax(seq))
        # seq k is stamped k / rate after seq 0: count the ones due before `until_s`
        published = int(seq[last] + np.floor((until_s - t[last]) * RATE_HZ + 1e-6)) + 1
        lost[ident] = published - int(seq.min()) - len(np.unique(seq))
    return lost


def test_sigkill_loses_at_most_the_flush_interval_and_a_clean_stop_none(
    harness: Harness, tmp_path: Path
) -> None:
    h = harness
    s = str(write_scenario(tmp_path / "s.toml", name="crash", count=BEACONS, duration=600.0))
    killed_out, clean_out = tmp_path / "killed.mcap", tmp_path / "clean.mcap"
    killed = h.spawn(
        "groundstation",
        "record",
        "--mission",
        "crash",
        "--out",
        str(killed_out),
        "--scenario",
        s,
        name="killed",
    )
    clean = h.spawn(
        "groundstation",
        "record",
        "--mission",
        "crash",
        "--out",
        str(clean_out),
        "--scenario",
        s,
        name="clean",
    )
    h.wait_alive("recorder", ["recorder"])
    h.spawn("beacon", "--scenario", s, "--all", name="beacons")
    h.spawn("drone", "--scenario", s, "--autostart", name="drone")
    h.wait_state("the drone flying with every beacon", lambda st: st.beacons == BEACONS, 60)
    time.sleep(3.0)  # record a while

    killed_at = h.clock.now_s()
    os.killpg(killed.pid, signal.SIGKILL)
    killed.wait(10)
    stopped_at = h.clock.now_s()
    os.killpg(clean.pid, signal.SIGINT)
    assert clean.wait(30) == 0, h.log("clean")

    # the clean stop: a finished file, every sample up to the stop, no gap
    data = load_mission(clean_out)
    stats = beacon_stats(data)
    assert stats["count"] == BEACONS, sorted(data.beacons)
    assert stats["lost"] == 0 and stats["duplicates"] == 0
    assert max(tail_loss(data, stopped_at - 0.2).values()) <= 0

    # the SIGKILL: recover, then count what is missing at the tail
    recovered = tmp_path / "recovered.mcap"
    assert cli_main(["recover", str(killed_out), str(recovered)]) == 0
    data = load_mission(recovered)
    stats = beacon_stats(data)
    assert stats["count"] == BEACONS
    assert stats["lost"] == 0  # nothing missing inside: only the tail
    lost = tail_loss(data, killed_at)
    bound = RATE_HZ * (DEFAULT_FLUSH_INTERVAL_S + SLACK_S)
    assert all(0 <= n <= bound for n in lost.values()), (lost, bound)
    assert sum(lost.values()) <= BEACONS * bound
