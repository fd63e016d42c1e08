"""``python -m drone --scenario FILE``: argparse only; :func:`run_drone` does the work."""

from __future__ import annotations

import argparse
import json
import sys
import threading
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from drone.vehicle_choice import flown_vehicle
from drone.vehicles import AutopilotError
from shared.cli import run_main
from shared.clock import MissionClock, add_clock_arguments, clock_from_args
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.lifecycle import add_lifecycle_arguments, die_with_parent, stop_on_signals
from shared.logbus import process_logging
from shared.scenario import load_scenario
from shared.session import (
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options_from_args,
)
from shared.vehicle_config import vehicle_from_flag

SWITCH_INTERVAL_S = 0.0005


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m drone",
        description="The drone: hears the beacons' RSSI, estimates the targets and flies"
        " over them. It waits IDLE for 'start' (python -m groundstation command start)"
        " unless --autostart is given; Ctrl-C or SIGTERM stops it.",
    )
    parser.add_argument("--scenario", type=Path, required=True, help="scenario TOML file")
    parser.add_argument("--strategy", default=None, help="override [drone] strategy")
    parser.add_argument("--seed", type=int, default=None, help="override [mission] seed")
    parser.add_argument(
        "--no-truth",
        action="store_true",
        help="do not publish the true pose (a real vehicle: no simulation truth)",
    )
    parser.add_argument(
        "--autostart", action="store_true", help="start at once instead of waiting for 'start'"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="after a restart: start from the vehicle's last pose, asked of the recorder"
        " (get on truth/drone/<id>, 1 s), else from the scenario's start",
    )
    parser.add_argument(
        "--vehicle",
        default=None,
        metavar="unicycle|mavlink:CONNECTION",
        help="override [vehicle]: the simulated unicycle, or a flight controller over MAVLink"
        " (mavlink:tcp:127.0.0.1:5760, mavlink:udp:HOST:PORT, mavlink:/dev/ttyACM0:57600)",
    )
    add_clock_arguments(parser)
    add_lifecycle_arguments(parser)
    add_zenoh_arguments(parser)
    parser.set_defaults(func=_run)
    return parser


def run_drone(
    scenario_path: Path,
    *,
    clock: MissionClock,
    zenoh: ZenohOptions,
    strategy: str | None = None,
    seed: int | None = None,
    publish_truth: bool = True,
    autostart: bool = False,
    parent_pid: int | None = None,
    resume: bool = False,
    vehicle: str | None = None,
) -> int:
    """Run the drone until SIGINT/SIGTERM; prints its statistics as JSON on stderr."""
    from drone.heap import bound_heap
    from drone.node import DroneNode, resume_pose

    bound_heap()  # before Zenoh's threads start (drone/heap.py)

    scenario = load_scenario(scenario_path, seed)
    scenario = replace(scenario, vehicle=vehicle_from_flag(scenario.vehicle, vehicle))
    # The intake thread must get the GIL soon after a sample arrives, even while the
    # control loop computes: hand the GIL over after 0.5 ms instead of 5 ms.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    stop = threading.Event()
    with stop_on_signals(stop):
        die_with_parent(parent_pid)
        mission = scenario.mission.name
        with (
            open_session(zenoh) as session,
            process_logging(session, mission, "drone", scenario.drone.id, clock) as log,
        ):
            initial = resume_pose(session, mission, scenario.drone.id) if resume else None
            if resume:
                where = "the scenario's start" if initial is None else f"{initial}"
                log.info(f"{scenario.drone.id} resuming from {where}")
            with flown_vehicle(session, scenario, clock) as flown:
                node = DroneNode(
                    session,
                    scenario,
                    clock,
                    strategy=strategy,
                    publish_truth=publish_truth,
                    autostart=autostart,
                    initial_pose=initial,
                    vehicle=flown,
                )
                log.info(
                    f"{scenario.drone.id} of mission {mission} up"
                    f" (strategy {node.core.strategy_name}, vehicle {scenario.vehicle.kind})"
                )
                node.run(stop)
            # Said while the session is still open, so the recording has it too.
            log.info(f"stopped in mode {node.core.mode}; dropped {dict(node.core.dropped)}")
            if node.failure is not None:
                log.error(f"stopped because {node.failure}")
    print(f"drone: stats {json.dumps(node.summary())}", file=sys.stderr)
    return EXIT_OK if node.failure is None else EXIT_GOAL_FAILED


def _run(args: argparse.Namespace) -> int:
    try:
        return run_drone(
            args.scenario,
            clock=clock_from_args(args),
            zenoh=zenoh_options_from_args(args),
            strategy=args.strategy,
            seed=args.seed,
            publish_truth=not args.no_truth,
            autostart=args.autostart,
            parent_pid=args.parent_pid,
            resume=args.resume,
            vehicle=args.vehicle,
        )
    except AutopilotError as exc:
        # the autopilot refused or was lost: the mission failed, the input was fine
        print(f"drone: error: {exc}", file=sys.stderr)
        return EXIT_GOAL_FAILED


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("drone", build_parser(), argv)
