"""``python -m beacon --scenario FILE --id b03`` (or ``--ids b01,b02,…``, or ``--all``).

argparse only; :func:`run_beacons` does the work. RSSI is simulated (``sim``, the
default) or read from ``--rssi-from FILE`` / ``--rssi-from -`` (standard input): lines
``<beacon-id> <rssi_dbm> [<stamp_s>]`` from a real radio's driver (:mod:`beacon.line_source`).
At the end of the lines the beacons stop once every reading is published, unless
``--follow``.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING

from shared.cli import run_main
from shared.clock import MissionClock, add_clock_arguments, clock_from_args
from shared.errors import RangecoverError
from shared.exits import EXIT_OK
from shared.keys import check_name
from shared.lifecycle import add_lifecycle_arguments, die_with_parent, stop_on_signals
from shared.logbus import process_logging
from shared.scenario import load_scenario
from shared.session import (
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options_from_args,
)

if TYPE_CHECKING:
    from beacon.line_source import LineRssiFeed
    from beacon.node import BeaconNode

SIM = "sim"

DESCRIPTION = """One or more beacons of a mission: each publishes its RSSI readings over Zenoh.

RSSI is simulated from the scenario (the default), or read from a file or standard
input (--rssi-from FILE or -): one reading a line, "<beacon-id> <rssi_dbm>" or
"<beacon-id> <rssi_dbm> <stamp_s>" (stamp: mission time in seconds; the reading is
published when that time comes, a line without a stamp at once). At the end of the
input the beacons stop once every reading is published, unless --follow is given.
Ctrl-C or SIGTERM stops them."""


class BeaconArgumentError(RangecoverError):
    """The beacons asked for cannot be hosted."""

    def __init__(self, what: str, reason: str) -> None:
        super().__init__(f"{what}: {reason}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m beacon",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--scenario", type=Path, required=True, help="scenario TOML file")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--id", dest="ids", action="append", help="a beacon id (repeatable)")
    which.add_argument(
        "--ids", dest="id_list", default=None, help="comma-separated beacon ids, one process"
    )
    which.add_argument("--all", action="store_true", help="every beacon of the scenario")
    parser.add_argument("--seed", type=int, default=None, help="override [mission] seed")
    parser.add_argument(
        "--rssi-from",
        default=SIM,
        metavar="sim|FILE|-",
        help="where RSSI comes from: the radio model (sim, default) or lines of a file/stdin",
    )
    parser.add_argument(
        "--follow",
        action="store_true",
        help="at the end of the lines keep running (a file: wait for more lines, as tail -f)",
    )
    add_clock_arguments(parser)
    add_lifecycle_arguments(parser)
    add_zenoh_arguments(parser)
    parser.set_defaults(func=_run)
    return parser


def run_beacons(
    scenario_path: Path,
    ids: Sequence[str] | None,
    *,
    clock: MissionClock,
    zenoh: ZenohOptions,
    seed: int | None = None,
    rssi_from: str = SIM,
    parent_pid: int | None = None,
    follow: bool = False,
) -> int:
    """Host the beacons ``ids`` (None: all of the scenario's) until SIGINT/SIGTERM, or,
    for line-fed RSSI without ``follow``, until every line's reading is published."""
    from beacon.line_source import LineRssiFeed
    from beacon.node import BeaconNode
    from beacon.rssi_source import RssiSource

    scenario = load_scenario(scenario_path, seed)
    chosen = _chosen_ids(scenario_path, scenario.beacon_ids(), ids, rssi_from == SIM)
    feed: LineRssiFeed | None = None
    sources: dict[str, RssiSource] | None = None
    stream: IO[bytes] | None = None
    if rssi_from != SIM:
        stream = _open_stream(rssi_from)
        feed = LineRssiFeed(chosen)
        sources = {ident: feed.source(ident) for ident in chosen}
    stop = threading.Event()
    try:
        with stop_on_signals(stop):
            die_with_parent(parent_pid)
            if feed is not None and stream is not None:
                feed.start(stream, follow=follow)
                if not follow:
                    _stop_when_drained(feed, stop)
            mission = scenario.mission.name
            with (
                open_session(zenoh) as session,
                process_logging(session, mission, "beacon", chosen[0], clock) as log,
            ):
                node = BeaconNode(session, scenario, chosen, clock, sources)
                log.info(
                    f"{len(chosen)} beacon(s) of mission {mission} up"
                    f" ({'simulated RSSI' if sources is None else 'RSSI from ' + rssi_from})"
                )
                node.run(stop)
                # Said while the session is still open, so the recording has it too.
                log.info(f"stopped after {node.published} samples")
    finally:
        if feed is not None:
            feed.close(0.1)
        if stream is not None and stream is not sys.stdin.buffer:
            stream.close()
    print(f"beacon: stats {json.dumps(_stats(node, feed))}", file=sys.stderr)
    return EXIT_OK


def _stats(node: BeaconNode, feed: LineRssiFeed | None) -> dict[str, object]:
    stats: dict[str, object] = {
        "published": node.published,
        "per_beacon": node.per_beacon,
        "withheld_stale_pose": node.withheld,
        "dropped_pose": node.bad_poses,
        "loop": None if node.loop is None else node.loop.stats.summary(),
    }
    if feed is not None:
        stats["lines_dropped"] = feed.dropped
        stats["lines_accepted"] = feed.accepted
    return stats


def _chosen_ids(
    scenario_path: Path, known: tuple[str, ...], ids: Sequence[str] | None, simulated: bool
) -> tuple[str, ...]:
    """The beacon ids to host (None: the scenario's); a simulated beacon must be in it."""
    chosen = tuple(known if ids is None else ids)
    if not chosen:
        raise BeaconArgumentError("--ids", "no beacon id given")
    for ident in chosen:
        check_name("beacon", ident)
    if len(set(chosen)) != len(chosen):
        raise BeaconArgumentError("--ids", "a beacon id is given twice")
    missing = [i for i in chosen if i not in known]
    if simulated and missing:
        raise BeaconArgumentError(
            f"{scenario_path}: beacon(s) {', '.join(missing)}",
            f"not in the scenario (known: {', '.join(known)})",
        )
    return chosen


def _stop_when_drained(feed: LineRssiFeed, stop: threading.Event) -> None:
    """Set ``stop`` once the feed's stream has ended and every reading is handed out."""

    def watch() -> None:
        while not stop.wait(DRAIN_POLL_S):
            if feed.drained:
                stop.set()

    threading.Thread(target=watch, name="rssi-drained", daemon=True).start()


DRAIN_POLL_S = 0.05


def _open_stream(rssi_from: str) -> IO[bytes]:
    if rssi_from == "-":
        return sys.stdin.buffer
    try:
        return open(rssi_from, "rb")
    except OSError as exc:
        raise BeaconArgumentError(
            f"--rssi-from {rssi_from}", f"cannot be read: {exc.strerror}"
        ) from None


def _run(args: argparse.Namespace) -> int:
    ids: list[str] | None
    if args.all:
        ids = None
    elif args.id_list is not None:
        ids = [i.strip() for i in args.id_list.split(",") if i.strip()]
    else:
        ids = args.ids
    return run_beacons(
        args.scenario,
        ids,
        clock=clock_from_args(args),
        zenoh=zenoh_options_from_args(args),
        seed=args.seed,
        rssi_from=args.rssi_from,
        parent_pid=args.parent_pid,
        follow=args.follow,
    )


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("beacon", build_parser(), argv)
