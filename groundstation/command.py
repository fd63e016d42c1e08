"""``python -m groundstation command NAME``: send one command to a drone's ``cmd`` queryable.

The drone answers with the mode it is in afterwards (:class:`CommandReply`); this
prints that mode on stdout. Exit 0 when the drone accepted the command, 1 when it
refused it or did not answer in time, 2 on bad input (flags, scenario, Zenoh config).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from shared.errors import MessageError, RangecoverError
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.keys import alive, check_name, drone_cmd
from shared.messages import Command, CommandReply, decode, encode
from shared.session import ZenohOptions, open_session

DEFAULT_DRONE = "d1"


class CommandError(RangecoverError):
    """A command got no usable reply."""

    def __init__(self, command: str, key: str, reason: str) -> None:
        self.command = command
        super().__init__(f"command {command!r} to {key}: {reason}")


class TargetError(RangecoverError):
    """The mission or drone to talk to is not given, or not usable."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)


@dataclass(frozen=True)
class Target:
    """Which drone of which mission a ground-station tool talks to."""

    mission: str
    drone: str


def resolve_target(scenario: Path | None, mission: str | None, drone: str | None) -> Target:
    """The mission and drone from ``--scenario FILE`` or ``--mission NAME [--drone ID]``
    (flags given beside a scenario override it)."""
    if scenario is not None:
        from shared.scenario import load_scenario

        loaded = load_scenario(scenario)
        mission = mission or loaded.mission.name
        drone = drone or loaded.drone.id
    if mission is None:
        raise TargetError("no mission: give --scenario FILE or --mission NAME")
    return Target(check_name("mission", mission), check_name("drone", drone or DEFAULT_DRONE))


def send_command(
    session: zenoh.Session, mission: str, drone: str, name: str, timeout_s: float = 5.0
) -> CommandReply:
    """Send ``name`` to the drone; its :class:`CommandReply` (``ok`` false if refused).

    Raises :class:`CommandError` when no drone answers within ``timeout_s`` or the
    answer is not a CommandReply.
    """
    key = drone_cmd(mission, drone)
    replies = session.get(key, payload=encode(Command(command=name)), timeout=timeout_s)
    for reply in replies:
        ok = reply.ok
        payload = ok.payload if ok is not None else reply.err.payload if reply.err else None
        if payload is None:
            continue
        try:
            return decode(CommandReply, payload.to_bytes())
        except MessageError as exc:
            raise CommandError(name, key, f"bad reply: {exc}") from None
    raise CommandError(name, key, f"no reply within {timeout_s:g} s (is the drone up?)")


def wait_for_drone(session: zenoh.Session, target: Target, timeout_s: float) -> bool:
    """Whether the drone's liveliness token is seen within ``timeout_s``: a peer that has
    just opened learns the drone's address by gossip, and a query sent before that link
    is up finds no queryable."""
    key = alive(target.mission, "drone", target.drone)
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        for reply in session.liveliness().get(key, timeout=max(0.05, min(0.5, left))):
            if reply.ok is not None:
                return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


def run_command(name: str, target: Target, zenoh_options: ZenohOptions, timeout_s: float) -> int:
    """Send ``name``, print the answered mode; 0 accepted, 1 refused or unanswered."""
    with open_session(zenoh_options) as session:
        if not wait_for_drone(session, target, timeout_s):
            print(
                f"command: drone {target.drone} of mission {target.mission} not heard"
                f" (no liveliness token) within {timeout_s:g} s",
                file=sys.stderr,
            )
            return EXIT_GOAL_FAILED
        try:
            reply = send_command(session, target.mission, target.drone, name, timeout_s)
        except CommandError as exc:
            print(f"command: {exc}", file=sys.stderr)
            return EXIT_GOAL_FAILED
    print(reply.mode)
    if not reply.ok:
        print(f"command: {name} refused by {target.drone}: {reply.error}", file=sys.stderr)
        return EXIT_GOAL_FAILED
    return EXIT_OK
