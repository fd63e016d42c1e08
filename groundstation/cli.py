"""``python -m groundstation SUBCOMMAND …``: argparse only.

Each subcommand's module is imported when it is chosen, so a tool that needs Zenoh does
not load it for ``simulate`` and the reverse. Handlers take typed values, never the
``argparse.Namespace``. Exit codes (INTERFACES.md): 0 success, 1 the mission failed its
goal, 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from shared.errors import RangecoverError
from shared.exits import EXIT_BAD_INPUT


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m groundstation", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="the whole mission in one process, deterministic")
    sim.add_argument("scenario", type=Path, help="scenario TOML file")
    sim.add_argument("--strategy", default=None, help="override [drone] strategy")
    sim.add_argument("--seed", type=int, default=None, help="override [mission] seed")
    sim.add_argument("--json", action="store_true", help="print only the JSON result")

    run = sub.add_parser("run", help="the mission as separate processes over Zenoh")
    run.add_argument("scenario", type=Path, help="scenario TOML file")
    run.add_argument("--time-scale", type=float, default=1.0, help="mission time runs S× wall time")
    run.add_argument("--out", type=Path, default=Path("logs"), help="folder for the MCAP file")
    run.add_argument("--json", action="store_true", help="print only the JSON result")
    run.add_argument("--strategy", default=None, help="override [drone] strategy")
    run.add_argument("--seed", type=int, default=None, help="override [mission] seed")
    run.add_argument(
        "--beacons-per-process", type=int, default=1, metavar="K", help="host K beacons per process"
    )
    run.add_argument(
        "--vehicle",
        choices=("unicycle", "sitl"),
        default=None,
        help="sitl: the drone flies ArduCopter SITL (RANGECOVER_SITL), started with the mission",
    )
    run.add_argument(
        "--no-report",
        dest="report",
        action="store_false",
        help="skip the analysis report (metrics, plots) written beside the recording",
    )
    from shared.session import add_zenoh_arguments

    record = sub.add_parser("record", help="record a mission's key space to MCAP")
    record.add_argument("--mission", required=True, help="mission name")
    record.add_argument("--out", type=Path, required=True, help="MCAP file to write")
    record.add_argument("--scenario", type=Path, default=None, help="scenario (attached)")
    add_zenoh_arguments(record)
    from shared.clock import add_clock_arguments
    from shared.lifecycle import add_lifecycle_arguments

    add_clock_arguments(record)
    add_lifecycle_arguments(record)
    from groundstation.recording.sinks import add_sink_arguments

    add_sink_arguments(record)

    replay = sub.add_parser("replay", help="republish a recording over Zenoh")
    replay.add_argument("file", type=Path, help="MCAP recording")
    replay.add_argument(
        "--rate", type=float, default=1.0, help="speed factor (default 1; 0 = as fast as possible)"
    )
    replay.add_argument(
        "--topics", nargs="+", default=None, metavar="KEY", help="only these key expressions"
    )
    replay.add_argument("--loop", action="store_true", help="start over at the end")
    replay.add_argument(
        "--delay",
        type=float,
        default=0.5,
        metavar="S",
        help="wait S seconds for Zenoh links before the first message (default 0.5)",
    )
    add_zenoh_arguments(replay)

    analyze = sub.add_parser("analyze", help="metrics, report and plots from recordings")
    analyze.add_argument("files", type=Path, nargs="+", metavar="FILE", help="MCAP recording(s)")
    analyze.add_argument(
        "--out", type=Path, default=None, help="output folder (default: <first file>-analysis)"
    )
    analyze.add_argument(
        "--rerun",
        action="store_true",
        help="also feed the recorded RSSI and pose through the current estimator (open loop)",
    )

    experiment = sub.add_parser(
        "experiment", help="regenerate the paper's evaluation (report + figures), both strategies"
    )
    experiment.add_argument(
        "name", metavar="NAME", help="table3, fig4, fig5, fig7, noise, channel or all"
    )
    experiment.add_argument("--out", type=Path, required=True, help="folder for the report")
    experiment.add_argument(
        "--seeds", type=int, default=None, metavar="N", help="seeds per configuration"
    )
    experiment.add_argument(
        "--workers", type=int, default=None, metavar="W", help="worker processes (default 2)"
    )
    experiment.add_argument("--quick", action="store_true", help="a tiny configuration")
    experiment.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the tasks on this dask.distributed scheduler (tcp://HOST:PORT)",
    )

    recover = sub.add_parser("recover", help="make a truncated recording whole and indexed")
    recover.add_argument("source", type=Path, metavar="IN", help="truncated MCAP file")
    recover.add_argument("target", type=Path, metavar="OUT", help="MCAP file to write")
    certs = sub.add_parser(
        "certs", help="CA, device certificates and the secure profile's Zenoh configs"
    )
    certs.add_argument("dir", type=Path, help="folder for the certificates (configs in DIR/zenoh)")
    certs.add_argument("--mission", default="mission", help="mission name of the access rules")
    certs.add_argument("--drone", default="d1", help="drone id")
    certs.add_argument(
        "--beacon", dest="beacons", action="append", default=[], help="beacon id (repeatable)"
    )
    certs.add_argument("--endpoint", default="tls/127.0.0.1:7447", help="the router's TLS endpoint")
    certs.add_argument(
        "--relay",
        action="store_true",
        help="the router is the drone's relay (topology c: python -m drone.relay), not the"
        " ground station's",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            from groundstation.simulate import run_simulate

            return run_simulate(
                args.scenario, strategy=args.strategy, seed=args.seed, json_only=args.json
            )
        if args.command == "run":
            from groundstation.launcher import run_mission

            return run_mission(
                args.scenario,
                time_scale=args.time_scale,
                out_dir=args.out,
                json_only=args.json,
                strategy=args.strategy,
                seed=args.seed,
                beacons_per_process=args.beacons_per_process,
                report=args.report,
                vehicle=args.vehicle,
            )
        if args.command == "record":
            from groundstation.recording.recorder import run_recorder
            from groundstation.recording.sinks import sink_options_from_args
            from shared.clock import clock_from_args
            from shared.session import zenoh_options_from_args

            return run_recorder(
                mission=args.mission,
                out=args.out,
                scenario=args.scenario,
                zenoh=zenoh_options_from_args(args),
                clock=clock_from_args(args),
                parent_pid=args.parent_pid,
                sink_options=sink_options_from_args(args),
            )
        if args.command == "replay":
            from groundstation.recording.replay import run_replay
            from shared.session import zenoh_options_from_args

            return run_replay(
                args.file,
                rate=args.rate,
                topics=args.topics,
                loop=args.loop,
                zenoh_options=zenoh_options_from_args(args),
                delay_s=args.delay,
            )
        if args.command == "analyze":
            from groundstation.analysis.analyze import run_analyze

            return run_analyze(args.files, out_dir=args.out, rerun=args.rerun)
        if args.command == "experiment":
            from groundstation.experiments.report import run_experiment

            return run_experiment(
                args.name,
                out_dir=args.out,
                seeds=args.seeds,
                workers=args.workers,
                quick=args.quick,
                scheduler=args.scheduler,
            )
        if args.command == "recover":
            from groundstation.recording.recover import run_recover

            return run_recover(args.source, args.target)
        if args.command == "certs":
            from groundstation.secure import run_certs

            return run_certs(
                args.dir,
                mission=args.mission,
                drone=args.drone,
                beacons=args.beacons,
                endpoint=args.endpoint,
                relay=args.relay,
            )
    except RangecoverError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    parser.error(f"unknown command {args.command!r}")
    return EXIT_BAD_INPUT
