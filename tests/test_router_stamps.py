"""Behind a Zenoh router (the drone's relay, plain TCP on loopback): every truth sample
of eight moving beacons in two processes reaches the recording. The beacons stamp truth
themselves; a sample a router stamped would carry the router's one id for all of them,
and the recorder's advanced subscriber would drop any that arrived after a newer one."""

from __future__ import annotations

import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest
from mcap.reader import make_reader

from shared import keys
from shared.clock import MissionClock
from shared.messages import Truth, decode
from shared.session import free_loopback_port, loopback_endpoint
from tests.mission_harness import ROOT, kill_group, wait_for

pytestmark = pytest.mark.timeout(90)

SCENARIO = """
[mission]
name = "stamps"
duration_s = 600.0
seed = 3
dt_s = 0.1
[drone]
start = [0.0, 0.0]
[radio]
rate_hz = 10.0
[targets]
count = 8
area = [0.0, 0.0, 10.0, 10.0]
speed_range = [0.05, 0.2]
direction_rad = 0.0
"""


def test_every_beacon_truth_sample_behind_a_router_is_recorded(tmp_path: Path) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO, encoding="utf-8")
    router = loopback_endpoint(free_loopback_port())
    clock = MissionClock.starting_in(3.0, 4.0)
    client = ["--mode", "client", "--connect", router, *clock.to_argv()]
    out = tmp_path / "r.mcap"
    started: list[subprocess.Popen[bytes]] = []

    def spawn(*argv: str) -> subprocess.Popen[bytes]:
        log = open(tmp_path / f"{len(started)}.log", "wb")  # noqa: SIM115
        process = subprocess.Popen(
            [sys.executable, "-m", *argv],
            cwd=ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        started.append(process)
        return process

    try:
        spawn("drone.relay", "--listen", router)
        time.sleep(1.0)
        recorder = spawn(
            "groundstation", "record", "--mission", "stamps", "--out", str(out), *client
        )
        time.sleep(1.0)
        s = str(scenario)
        spawn("beacon", "--scenario", s, "--ids", "b01,b02,b03,b04", *client)
        spawn("beacon", "--scenario", s, "--ids", "b05,b06,b07,b08", *client)
        wait_for("mission time 12 s", lambda: clock.now_s() > 12.0, timeout_s=30, every_s=0.1)
        for process in started[2:]:
            kill_group(process)
        time.sleep(0.5)
        kill_group(recorder, grace_s=15)
    finally:
        for process in started:
            kill_group(process)
    stamps: dict[str, list[int]] = defaultdict(list)
    with open(out, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            chunks = keys.chunks_after_prefix("stamps", channel.topic) or []
            if chunks[:2] == ["truth", "beacon"]:
                stamps[chunks[2]].append(decode(Truth, message.data).stamp_ns)
    assert len(stamps) == 8
    period = 100_000_000
    for beacon, series in stamps.items():
        series.sort()
        expected = (series[-1] - series[0]) // period + 1
        assert expected > 80, (beacon, expected)
        assert len(series) == expected, f"{beacon}: {expected - len(series)} truth samples missing"
