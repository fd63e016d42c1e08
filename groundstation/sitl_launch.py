"""The two steps ``run --vehicle sitl`` adds to a launch: SITL up before the drone, and a
landing once the drone is over the optimum."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from groundstation.command import CommandError, send_command
from groundstation.sitl import SitlPaths, running_sitl
from shared.errors import MessageError
from shared.keys import drone_state
from shared.messages import DroneState, decode
from shared.scenario import Scenario


def start_sitl_for(
    paths: SitlPaths,
    stack: contextlib.ExitStack,
    scenario: Scenario,
    time_scale: float,
    log_dir: Path,
    say: Callable[[str], None],
) -> list[str]:
    """ArduCopter SITL for this launch, stopped when ``stack`` unwinds (its log copied to
    ``log_dir``); the drone's ``--vehicle`` flag for it."""
    heading = scenario.drone.heading_rad
    sitl = stack.enter_context(running_sitl(paths, time_scale, heading, keep_dir=log_dir))
    say(
        f"ArduCopter SITL (instance {sitl.instance}, speed-up {time_scale:g}) on"
        f" {sitl.connection}; a ground station may attach alongside on"
        f" tcp:127.0.0.1:{sitl.gcs_port} (mavproxy.py --master tcp:127.0.0.1:{sitl.gcs_port}"
        " --source-system 250)"
    )
    return ["--vehicle", f"mavlink:{sitl.connection}"]


def land_and_wait(
    session: zenoh.Session,
    mission: str,
    drone: str,
    timeout_s: float,
    stop: threading.Event,
    say: Callable[[str], None],
) -> str | None:
    """``land``, then wait up to ``timeout_s`` (wall) for the drone to say LANDED; None
    when it did, else what went wrong."""
    try:
        reply = send_command(session, mission, drone, "land")
    except CommandError as exc:
        return f"land: {exc}"
    say(f"  goal reached: land (drone in {reply.mode})")
    deadline = time.monotonic() + timeout_s
    states = session.declare_subscriber(drone_state(mission, drone), zenoh.handlers.RingChannel(4))
    try:
        while time.monotonic() < deadline and not stop.wait(0.05):
            sample = states.try_recv()
            if sample is None:
                continue
            with contextlib.suppress(MessageError):
                if decode(DroneState, sample.payload.to_bytes()).mode == "LANDED":
                    say("  landed")
                    return None
    finally:
        states.undeclare()
    return "the drone did not report LANDED after land"
