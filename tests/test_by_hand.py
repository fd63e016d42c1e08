"""The README's mission by hand on one machine, step by step: a recorder listening on the
hub endpoint, the beacons and the drone connecting to it with the same clock flags, then
``groundstation command`` start / hold / resume / land, then ``analyze`` (real processes,
real Zenoh, the real recording)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.session import free_loopback_port, loopback_endpoint
from tests.mission_harness import ROOT, kill_group, run_module, wait_for

pytestmark = pytest.mark.timeout(240)
SCENARIO = str(ROOT / "scenarios" / "fig5.toml")


def test_the_readme_mission_by_hand(tmp_path: Path) -> None:
    hub = loopback_endpoint(free_loopback_port())
    clock = ["--epoch-ns", str(time.time_ns()), "--time-scale", "5"]
    recording = tmp_path / "by-hand.mcap"
    steps = [
        ["groundstation", "record", "--mission", "fig5", "--scenario", SCENARIO,
         "--out", str(recording), "--listen", hub, *clock],
        ["beacon", "--scenario", SCENARIO, "--all", "--connect", hub, *clock],
        ["drone", "--scenario", SCENARIO, "--connect", hub, *clock],
    ]  # fmt: skip
    processes: list[subprocess.Popen[bytes]] = []
    try:
        for argv in steps:
            log = open(tmp_path / f"{argv[0]}.log", "wb")  # noqa: SIM115
            processes.append(
                subprocess.Popen(
                    [sys.executable, "-m", *argv],
                    cwd=ROOT,
                    stdout=log,
                    stderr=log,
                    start_new_session=True,
                )
            )
            log.close()
        target = ["--scenario", SCENARIO, "--connect", hub]

        def command(name: str) -> tuple[int, str]:
            done = run_module("groundstation", "command", name, *target, "--timeout", "20")
            return done.returncode, done.stdout.strip()

        def status() -> dict[str, object]:
            done = run_module("groundstation", "status", *target, "--once", "--json")
            assert done.returncode == 0, done.stderr
            snap: dict[str, object] = json.loads(done.stdout)
            return snap

        wait_for("ten beacons heard", lambda: len(status()["beacons"]) == 10, 60, 0.5)
        assert status()["mode"] == "IDLE"
        assert command("start") == (0, "NAVIGATING")
        assert command("hold") == (0, "HOLDING")
        assert command("resume") == (0, "NAVIGATING")
        assert command("resume")[0] == 1  # not holding: refused
        wait_for("the goal", lambda: status()["goal_reached"] is True, 60, 0.5)
        assert command("land") == (0, "LANDING")
    finally:
        for process in reversed(processes[1:]):
            kill_group(process)
        if processes:
            processes[0].send_signal(signal.SIGINT)
            processes[0].wait(30)
            kill_group(processes[0])
    assert processes[0].returncode == 0, (tmp_path / "groundstation.log").read_text()
    done = run_module("groundstation", "analyze", str(recording), "--out", str(tmp_path / "a"))
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert metrics["converged"] is True and metrics["start_s"] > 0
    assert metrics["final"]["ratio"] == pytest.approx(1.0, abs=0.01)
    # every time counts from the start, wherever it came in the recording
    assert 0 < metrics["time_to_converge_s"] <= metrics["duration_s"] < 120
