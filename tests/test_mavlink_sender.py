"""The setpoint sender process (drone.setpoint_sender) against a fake autopilot: a TCP
server on loopback that sends ArduPilot heartbeats and decodes what it is sent."""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil

from drone.frames import Setpoint
from drone.mavlink_link import MavlinkLink
from drone.setpoint_sender import POSITION_VELOCITY_YAW_MASK
from shared.clock import MissionClock
from shared.vehicle_config import Endpoint
from tests.mission_harness import ROOT, wait_for

mavlink = mavutil.mavlink
SETPOINT = Setpoint(1.0, -2.0, -5.0, 0.25, -0.5, 0.0, 1.5, 0.1)


class _Writer:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, buf: bytes) -> None:
        self.sock.sendall(buf)


class FakeAutopilot:
    """Accepts one connection; heartbeats as system 1 every 0.1 s (with ``simulator``,
    also a simulator's SIMSTATE and LOCAL_POSITION_NED every 0.02 s, at home); keeps every
    SET_POSITION_TARGET_LOCAL_NED it decodes."""

    def __init__(self, simulator: bool = False) -> None:
        self.simulator = simulator
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.setpoints: list[object] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.server.settimeout(10.0)
        client, _ = self.server.accept()
        client.settimeout(0.05)
        with client:
            try:
                self._talk(client)
            except OSError:  # the drone closed the link
                return

    def _talk(self, client: socket.socket) -> None:
        mav = mavlink.MAVLink(_Writer(client), srcSystem=1, srcComponent=1)
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        beat = told = 0.0
        while not self.stop.is_set():
            if time.monotonic() - beat > 0.1:
                beat = time.monotonic()
                mav.heartbeat_send(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0
                )
            if self.simulator and time.monotonic() - told > 0.02:
                told = time.monotonic()
                mav.local_position_ned_send(0, 0.0, 0.0, -5.0, 0.0, 0.0, 0.0)
                mav.simstate_send(0, 0, 0, 0, 0, 0, 0, 0, 0, 350000000, 1490000000)
            try:
                data = client.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    with self.lock:
                        self.setpoints.append(msg)

    def count(self) -> int:
        with self.lock:
            return len(self.setpoints)

    def newest(self) -> object:
        with self.lock:
            return self.setpoints[-1]

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.server.close()


@pytest.fixture
def autopilot() -> Iterator[FakeAutopilot]:
    fake = FakeAutopilot()
    yield fake
    fake.close()


def _values(msg: object) -> tuple[float, ...]:
    names = ("x", "y", "z", "vx", "vy", "vz", "yaw", "yaw_rate")
    return tuple(getattr(msg, n) for n in names)


def _link(autopilot: FakeAutopilot) -> MavlinkLink:
    link = MavlinkLink(Endpoint(f"tcp:127.0.0.1:{autopilot.port}"), MissionClock.starting_in())
    assert link.wait_heartbeat(10.0) == "ArduPilot"
    return link


def test_the_sender_process_streams_the_newest_setpoint_and_reports_on_close(
    autopilot: FakeAutopilot,
) -> None:
    link = _link(autopilot)
    link.start()
    try:
        assert link.sender is not None and link.sender.alive()
        assert link.sender.process is not None and link.sender.process.pid != os.getpid()
        link.stream(SETPOINT)
        wait_for("5 setpoints", lambda: autopilot.count() >= 5, timeout_s=10.0)
        msg = autopilot.newest()
        assert _values(msg) == pytest.approx(_values_of(SETPOINT), abs=1e-6)
        assert msg.type_mask == POSITION_VELOCITY_YAW_MASK  # type: ignore[attr-defined]
        assert (msg.target_system, msg.target_component) == (1, 1)  # type: ignore[attr-defined]
        moved = Setpoint(3.0, 4.0, -6.0, 0.0, 0.0, -0.5, -1.0, 0.0)
        link.stream(moved)
        wait_for(
            "the new setpoint",
            lambda: _values(autopilot.newest()) == pytest.approx(_values_of(moved), abs=1e-6),
            timeout_s=10.0,
        )
        link.stream(None)
        # Stopped: no setpoint for 20 periods running (1 s at time scale 1), then none more.
        last = [autopilot.count(), time.monotonic()]

        def quiet() -> bool:
            n = autopilot.count()
            if n != last[0]:
                last[:] = [n, time.monotonic()]
            return time.monotonic() - last[1] > 1.0

        wait_for("the stream to stop", quiet, timeout_s=15.0)
        assert link.sender_ok
    finally:
        link.close()
    report = link.sender_report
    assert report is not None and report.complete
    assert len(report.setpoints_ns) == autopilot.count()  # each one reported was sent
    assert link.sender is not None and not link.sender.alive()


def _values_of(s: Setpoint) -> tuple[float, ...]:
    return (s.north, s.east, s.down, s.v_north, s.v_east, s.v_down, s.yaw, s.yaw_rate)


def test_a_dead_sender_is_seen_and_the_drone_sends_the_setpoints_itself(
    autopilot: FakeAutopilot,
) -> None:
    link = _link(autopilot)
    link.start()
    try:
        assert link.sender is not None and link.sender.process is not None
        assert link.sender_ok
        link.sender.process.kill()
        link.sender.process.wait(5.0)
        assert not link.sender_ok
        before = autopilot.count()
        link.stream(SETPOINT)  # sent once, from this process
        wait_for("the setpoint", lambda: autopilot.count() == before + 1, timeout_s=10.0)
        assert _values(autopilot.newest()) == pytest.approx(_values_of(SETPOINT), abs=1e-6)
    finally:
        link.close()
    assert link.sender_report is not None and not link.sender_report.complete


def test_a_dead_sender_makes_the_vehicle_link_lost(
    autopilot: FakeAutopilot, tmp_path: Path
) -> None:
    from drone.mavlink_vehicle import MavlinkVehicle
    from shared.scenario import load_scenario

    text = (ROOT / "scenarios" / "fig5_sitl.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("tcp:127.0.0.1:5760", f"tcp:127.0.0.1:{autopilot.port}"))
    clock = MissionClock.starting_in()
    vehicle = MavlinkVehicle(load_scenario(path), clock)
    try:
        vehicle.link.wait_heartbeat(10.0)
        vehicle.link.start()
        wait_for("heard", lambda: vehicle.link_ok(clock.now_ns()), timeout_s=10.0)
        sender = vehicle.link.sender
        assert sender is not None and sender.process is not None
        sender.process.kill()
        sender.process.wait(5.0)
        assert not vehicle.link_ok(clock.now_ns())
        assert vehicle.link.heard_ns is not None  # the autopilot is still heard
    finally:
        vehicle.close()


def test_the_simulator_truth_is_handed_on_as_it_comes_without_a_control_loop(
    tmp_path: Path,
) -> None:
    # Nobody asks for a pose: the truth comes from the receiving thread, at most once per
    # period of mission time, and not once the sink is taken back.
    from drone.frames import Geodetic
    from drone.mavlink_vehicle import MavlinkVehicle
    from shared.scenario import load_scenario

    fake = FakeAutopilot(simulator=True)
    text = (ROOT / "scenarios" / "fig5_sitl.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("tcp:127.0.0.1:5760", f"tcp:127.0.0.1:{fake.port}"))
    clock = MissionClock.starting_in()
    vehicle = MavlinkVehicle(load_scenario(path), clock)
    got: list[tuple[int, tuple[float, float, float]]] = []
    try:
        vehicle.link.wait_heartbeat(10.0)
        vehicle.link.start()
        vehicle.home = Geodetic(35.0, 149.0)
        period_ns = 100_000_000
        assert vehicle.stream_truth(lambda t, pose: got.append((t, pose.xyz())), period_ns)
        wait_for("10 truths", lambda: len(got) >= 10, timeout_s=20.0)
        assert vehicle.stream_truth(None, 0)
        taken = len(got)
        time.sleep(0.3)
        assert len(got) == taken
        stamps = [t for t, _ in got]
        assert min(b - a for a, b in itertools.pairwise(stamps)) >= period_ns
        assert all(abs(x) < 1e-6 and abs(y) < 1e-6 and z == 5.0 for _, (x, y, z) in got)
    finally:
        vehicle.close()
        fake.close()


_DRONE = """
import sys, time
from drone.mavlink_link import MavlinkLink
from shared.clock import MissionClock
from shared.vehicle_config import Endpoint
link = MavlinkLink(Endpoint(sys.argv[1]), MissionClock.starting_in())
link.wait_heartbeat(10.0)
link.start()
print(link.sender.process.pid, flush=True)
time.sleep(60)
"""


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return True
    return state in ("Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_sender_never_outlives_the_drone(autopilot: FakeAutopilot) -> None:
    drone = subprocess.Popen(
        [sys.executable, "-c", _DRONE, f"tcp:127.0.0.1:{autopilot.port}"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert drone.stdout is not None
        sender_pid = int(drone.stdout.readline())
        assert not _gone(sender_pid)
        os.kill(drone.pid, signal.SIGKILL)  # the drone alone, not its process group
        drone.wait(5.0)
        wait_for("the sender to exit", lambda: _gone(sender_pid), timeout_s=10.0)
    finally:
        if drone.poll() is None:
            drone.kill()
            drone.wait()
        if drone.stdout is not None:
            drone.stdout.close()


def test_a_reopened_connection_is_served_from_the_drone(autopilot: FakeAutopilot) -> None:
    link = _link(autopilot)
    link.start()
    try:
        assert link.sender is not None and link.sender.serves(link.conn)
        old = link.conn.port
        # pymavlink re-opens a closed TCP link on a new descriptor: here, a duplicate
        link.conn.port = socket.socket(fileno=os.dup(old.fileno()))
        old.close()
        before = autopilot.count()
        link.stream(SETPOINT)
        assert link.sender_report is not None and link.sender_report.complete
        assert not link.sender.alive() and link.sender_ok  # stopped, not failed
        wait_for("the setpoint", lambda: autopilot.count() > before, timeout_s=10.0)
        assert _values(autopilot.newest()) == pytest.approx(_values_of(SETPOINT), abs=1e-6)
    finally:
        link.close()
