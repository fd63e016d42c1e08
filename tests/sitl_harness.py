"""ArduCopter SITL flights for the tests: SITL in a temporary directory, the beacons and
the drone as real processes on a :class:`~tests.mission_harness.Harness`, the drone's
MAVLink link through a TCP proxy that the test can cut, and the autopilot's heartbeat
as the drone republishes it."""

from __future__ import annotations

import contextlib
import select
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import zenoh

from groundstation.command import send_command
from groundstation.sitl import Sitl, SitlPaths, running_sitl
from shared import keys
from shared.messages import AutopilotHeartbeat, CommandReply, decode
from shared.scenario import load_scenario
from tests.mission_harness import ROOT, Harness, kill_group, wait_for

SCENARIO = ROOT / "scenarios" / "fig5_sitl.toml"
TIME_SCALE = 10.0
MISSION = "fig5sitl"


class LinkProxy:
    """A TCP proxy between the drone and SITL on loopback; ``cut`` drops everything both
    ways (a radio out of range) until ``restore``."""

    def __init__(self, target_port: int) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.target_port = target_port
        self.cut_event = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.listener.settimeout(0.2)
        while not self.stop.is_set():
            try:
                client, _ = self.listener.accept()
            except TimeoutError:
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port))
                self._pump(client, upstream)
            except OSError:  # either end went away (the drone killed, SITL stopped)
                client.close()

    def _pump(self, a: socket.socket, b: socket.socket) -> None:
        peer = {a: b, b: a}
        with a, b:
            while not self.stop.is_set():
                ready, _, _ = select.select([a, b], [], [], 0.1)
                for sock in ready:
                    data = sock.recv(65536)
                    if not data:
                        return
                    if not self.cut_event.is_set():
                        peer[sock].sendall(data)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.listener.close()


class Flight:
    """SITL, the beacons and the drone of ``fig5_sitl.toml``, the drone through a proxy."""

    def __init__(self, harness: Harness, sitl: Sitl, proxy: LinkProxy) -> None:
        self.harness = harness
        self.sitl = sitl
        self.proxy = proxy
        self.session = harness.session
        self.heartbeats = self.session.declare_subscriber(
            keys.drone_autopilot(MISSION, "d1", "heartbeat"), zenoh.handlers.RingChannel(1)
        )
        self.autopilot: AutopilotHeartbeat | None = None

    def command(self, name: str) -> CommandReply:
        return send_command(self.session, MISSION, "d1", name)

    def autopilot_mode(self) -> str | None:
        newest = None
        while (sample := self.heartbeats.try_recv()) is not None:
            newest = sample
        if newest is not None:
            self.autopilot = decode(AutopilotHeartbeat, newest.payload.to_bytes())
        return None if self.autopilot is None else self.autopilot.mode

    def wait_autopilot_mode(self, mode: str, timeout_s: float = 10.0) -> None:
        wait_for(f"autopilot mode {mode}", lambda: self.autopilot_mode() == mode, timeout_s)


@contextlib.contextmanager
def flight(tmp_path: Path, paths: SitlPaths, time_scale: float = TIME_SCALE) -> Iterator[Flight]:
    scenario = load_scenario(SCENARIO)
    harness = Harness(tmp_path, MISSION, time_scale=time_scale)
    try:
        with running_sitl(paths, time_scale, scenario.drone.heading_rad) as sitl:
            proxy = LinkProxy(sitl.port)
            try:
                ids = ",".join(scenario.beacon_ids())
                harness.spawn("beacon", "--scenario", str(SCENARIO), "--ids", ids, name="b")
                harness.spawn(
                    "drone",
                    "--scenario",
                    str(SCENARIO),
                    "--vehicle",
                    f"mavlink:tcp:127.0.0.1:{proxy.port}",
                    name="drone",
                )
                harness.wait_alive("drone", ["d1"], timeout_s=60.0)
                flown = Flight(harness, sitl, proxy)
                try:
                    yield flown
                finally:
                    flown.heartbeats.undeclare()
            finally:
                for process in harness.processes:
                    kill_group(process)
                proxy.close()
    finally:
        harness.close()
