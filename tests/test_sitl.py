"""Flights on ArduCopter SITL: ArduPilot's own flight code (EKF, GUIDED, failsafes,
fences) with its simulated physics, at speed-up 10 (the mission's time scale); the
whole fig5 mission, whose result depends on the drone's control loop keeping up, at 5.

Skipped unless ``RANGECOVER_SITL`` names an ArduCopter SITL binary."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.sitl import HOW_TO_BUILD, sitl_paths
from shared import keys
from shared.messages import AUTOPILOT_MESSAGE_TYPES
from tests.mission_harness import run_module, wait_for
from tests.sitl_harness import MISSION, SCENARIO, TIME_SCALE, flight

QUALITY_TIME_SCALE = 5.0
"""The fig5 mission's speed-up: at 10, on 2 cores beside SITL, ten beacon processes and
the recorder, the drone's loop made 89 of ~1 200 ticks in one run of the full suite (its
work p99 0.41 s wall against 0.01 s per tick) and missed the goal; at 5 it overran
20-43 of ~290 ticks in eight runs."""

PATHS = sitl_paths()
if PATHS is None:
    pytest.skip(HOW_TO_BUILD, allow_module_level=True)


def test_fig5_mission_on_sitl_ends_over_the_optimum_covering_every_target(
    tmp_path: Path,
) -> None:
    done = run_module(
        "groundstation",
        "run",
        str(SCENARIO),
        "--vehicle",
        "sitl",
        "--time-scale",
        f"{QUALITY_TIME_SCALE:g}",
        "--out",
        str(tmp_path),
        "--json",
        "--no-report",
        timeout_s=150.0,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout)
    assert result["converged"] and result["covered"]
    # Over the optimum: within 0.09 m of the centre of a 4.29 m circle. The EKF's own
    # position differs from SITL's truth by 0.01-0.05 m, so the ratio measured 1.001-1.015
    # over seven runs on 2 cores (the target figure, <= 1.01, is python -m bench sitl's).
    assert result["ratio"] <= 1.02
    (mcap,) = tmp_path.glob("*.mcap")
    schemas: dict[str, str] = {}
    with open(mcap, "rb") as stream:
        for schema, channel, _message in make_reader(stream).iter_messages():
            schemas[channel.topic] = schema.name if schema else ""
    for name, message_type in AUTOPILOT_MESSAGE_TYPES.items():
        topic = keys.drone_autopilot(MISSION, "d1", name)
        assert schemas.get(topic) == message_type.__name__, topic
    (logs,) = tmp_path.glob("*.logs")
    drone_log = (logs / "drone.log").read_text()
    assert "autopilot: ArduPilot" in drone_log
    assert "autopilot fence: 4 item(s) uploaded, read back, enabled" in drone_log
    assert "autopilot says:" in drone_log  # STATUSTEXT reaches the operator's log


def test_hold_resume_land_abort_are_obeyed_by_the_autopilot(tmp_path: Path) -> None:
    assert PATHS is not None
    with flight(tmp_path, PATHS) as f:
        f.wait_autopilot_mode("GUIDED")
        assert f.command("start").ok
        h = f.harness
        h.wait_state("moving", lambda s: s.mode == "NAVIGATING" and s.speed_mps > 0.3)
        assert f.command("hold").mode == "HOLDING"
        held = h.wait_state("held", lambda s: s.mode == "HOLDING")
        time.sleep(3.0 / TIME_SCALE)  # 3 s of mission time
        still = h.wait_state("still held", lambda s: s.mode == "HOLDING")
        moved = (
            (still.position[0] - held.position[0]) ** 2
            + (still.position[1] - held.position[1]) ** 2
        ) ** 0.5
        assert moved < 0.3  # it was flying at 0.5 m/s: it stopped, and stays
        assert f.autopilot_mode() == "GUIDED"
        assert f.command("resume").ok
        h.wait_state("moving again", lambda s: s.mode == "NAVIGATING" and s.speed_mps > 0.3)
        assert f.command("land").mode == "LANDING"
        f.wait_autopilot_mode("LAND")
        assert f.command("abort").mode == "ABORTED"
        f.wait_autopilot_mode("RTL")


def test_link_cut_holds_then_resumes_and_sigkill_hands_over_to_the_failsafe(
    tmp_path: Path,
) -> None:
    assert PATHS is not None
    with flight(tmp_path, PATHS) as f:
        f.wait_autopilot_mode("GUIDED")
        assert f.command("start").ok
        h = f.harness
        h.wait_state("moving", lambda s: s.mode == "NAVIGATING" and s.speed_mps > 0.3)
        f.proxy.cut_event.set()
        h.wait_state("holding on the cut", lambda s: s.mode == "HOLDING", timeout_s=2.0)
        # The autopilot's GCS failsafe counts 5 s of its time from our last heartbeat
        # before the cut (1 s period) to the first after it; the cut lasts the drone's
        # detection (1 s without the autopilot), this hold and the test's polling. Held
        # 3 s, the drone saw the link gone 3.2 s and the failsafe fired (1 full-suite run).
        time.sleep(1.0 / TIME_SCALE)
        f.proxy.cut_event.clear()
        h.wait_state("resumed after the cut", lambda s: s.mode == "NAVIGATING", timeout_s=2.0)
        assert f.autopilot_mode() == "GUIDED"  # the cut was shorter than its failsafe
        log = h.log("drone")
        assert "autopilot link lost" in log and "autopilot link back" in log
        h.wait_state("moving", lambda s: s.speed_mps > 0.3)
        drone = h.processes[-1]
        os.killpg(drone.pid, signal.SIGKILL)
        drone.wait(5)
        # Nobody republishes the autopilot's telemetry now: watch it on its GCS port.
        from pymavlink import mavutil

        gcs = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{f.sitl.gcs_port}", source_system=250, autoreconnect=False
        )
        try:

            def failsafe() -> bool:
                msg = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                return msg is not None and mavutil.mode_string_v10(msg) in ("RTL", "LAND")

            wait_for("the autopilot's GCS failsafe", failsafe, timeout_s=3.0, every_s=0.0)
        finally:
            gcs.close()


def test_fence_upload_and_read_back_circle(tmp_path: Path) -> None:
    from drone.autopilot_setup import fence_items, mission_points, read_fence, upload_fence
    from drone.frames import MissionFrame
    from drone.mavlink_vehicle import MavlinkVehicle
    from groundstation.sitl import running_sitl
    from shared.clock import MissionClock
    from shared.scenario import GeofenceConfig, load_scenario

    assert PATHS is not None
    scenario = load_scenario(SCENARIO)
    with running_sitl(PATHS, TIME_SCALE, 0.0) as sitl:
        text = SCENARIO.read_text().replace("tcp:127.0.0.1:5760", sitl.connection)
        path = tmp_path / "s.toml"
        path.write_text(text)
        scenario = load_scenario(path)
        vehicle = MavlinkVehicle(scenario, MissionClock.starting_in(0.0, TIME_SCALE))
        try:
            vehicle.link.wait_heartbeat(10.0)
            vehicle.link.start()
            home = vehicle._wait_home(time.monotonic() + 20.0)
            frame = MissionFrame(0.0, 0.0)
            fence = GeofenceConfig(circle=(4.0, 3.0, 12.5))
            items = fence_items(fence, frame, home)
            upload_fence(vehicle.link, items)
            back = read_fence(vehicle.link)
            ((x, y, r),) = mission_points(back, frame, home)
            assert abs(x - 4.0) < 0.02 and abs(y - 3.0) < 0.02 and abs(r - 12.5) < 1e-3
        finally:
            vehicle.close()
