"""``python -m drone.relay``: the Zenoh router on the drone device (topology c, Fig. 1).

The beacons reach the drone over its short-range radio, the ground station over the
backhaul; both are clients of this router, and so is the flight program (``python -m
drone --connect …``). The router is a process of its own, not the flight program's
session, because a router's access control binds the sessions connected to it and not
its own: under the ``secure`` profile (``groundstation certs --relay``) the rules bind the
flight program too, e.g. it may never subscribe to ``truth/**``.

Without a configuration file it is a router listening on the ``--listen`` endpoints
(multicast scouting off) with the lossy-link profile of ``shared.session.LOSSY_LINK``.
It holds the session until SIGINT/SIGTERM and then closes it.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import threading
from collections.abc import Sequence

from shared.errors import RangecoverError
from shared.exits import EXIT_BAD_INPUT, EXIT_OK
from shared.lifecycle import add_lifecycle_arguments, die_with_parent, stop_on_signals
from shared.session import (
    LOSSY_LINK,
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options_from_args,
)

POLL_S = 0.5
"""How often the main thread wakes while waiting for a stop signal."""

_log = logging.getLogger("rangecover.relay")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m drone.relay",
        description="The Zenoh router on the drone device: beacons, the drone program and"
        " the ground station connect to it. Ctrl-C or SIGTERM stops it.",
    )
    add_lifecycle_arguments(parser)
    add_zenoh_arguments(parser)
    return parser


def relay_options(options: ZenohOptions) -> ZenohOptions:
    """``options`` with router mode unless a file or ``--mode`` says otherwise, and,
    without a file, the lossy-link profile under any ``--zenoh-set``: above all the short
    wait on a full queue, so that a dead ground station does not hold up what the relay
    forwards to the drone."""
    if options.config_file is not None:
        return options
    return dataclasses.replace(
        options, mode=options.mode or "router", extra={**LOSSY_LINK, **options.extra}
    )


def run_relay(options: ZenohOptions, *, parent_pid: int | None = None) -> int:
    """Run the router until SIGINT/SIGTERM."""
    stop = threading.Event()
    with stop_on_signals(stop):
        die_with_parent(parent_pid)
        with open_session(relay_options(options)) as session:
            _log.info("relay %s up", session.info.zid())
            while not stop.wait(POLL_S):
                pass
            _log.info("relay stopping")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s relay: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        return run_relay(zenoh_options_from_args(args), parent_pid=args.parent_pid)
    except RangecoverError as exc:
        print(f"relay: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
