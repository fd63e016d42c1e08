"""``python -m groundstation COMMAND …``: argparse only.

Each subcommand's module is imported when it is chosen, so a tool that needs Zenoh does
not load it for ``simulate`` and the reverse. Each parser names its handler with
``set_defaults(func=…)``; a handler unpacks the namespace into typed values for the
module's ``run_…`` function.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from shared.cli import run_main

DESCRIPTION = """\
The ground station of a rangecover mission: simulate or run a whole mission, record,
replay and analyse it, command and watch a drone, make the secure profile's certificates.

Exit codes: 0 success; 1 the mission ran but failed its goal (or a command was
refused); 2 bad input (one line names the file, the key and what is wrong)."""


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{text} is below 0")
    return value


def _simulate(args: argparse.Namespace) -> int:
    from drone.heap import bound_heap
    from groundstation.recording.reproduce import is_mcap, recorded_mission
    from groundstation.simulate import run_simulate, run_simulate_scenario

    bound_heap()  # the drone core runs here: the drone process's heap (drone/heap.py)

    if not is_mcap(args.scenario):
        return run_simulate(
            args.scenario, strategy=args.strategy, seed=args.seed, json_only=args.json
        )
    recorded = recorded_mission(args.scenario)
    return run_simulate_scenario(
        recorded.scenario(args.seed),
        strategy=args.strategy or recorded.str_override("strategy"),
        json_only=args.json,
    )


def _run(args: argparse.Namespace) -> int:
    from groundstation.launcher import run_mission
    from groundstation.recording.reproduce import is_mcap, recorded_mission

    scenario, strategy, seed = args.scenario, args.strategy, args.seed
    time_scale, per_process = args.time_scale, args.beacons_per_process
    if is_mcap(args.scenario):
        recorded = recorded_mission(args.scenario)
        scenario = recorded.write_scenario(args.out / f"{args.scenario.stem}-scenario")
        strategy = strategy or recorded.str_override("strategy")
        seed = seed if seed is not None else recorded.int_override("seed")
        time_scale = time_scale or recorded.float_override("time_scale")
        per_process = per_process or recorded.int_override("beacons_per_process")
    return run_mission(
        scenario,
        time_scale=time_scale or 1.0,
        out_dir=args.out,
        json_only=args.json,
        strategy=strategy,
        seed=seed,
        beacons_per_process=per_process or 1,
        report=args.report,
        vehicle=args.vehicle,
        live_port=args.live,
    )


def _record(args: argparse.Namespace) -> int:
    from groundstation.recording.reproduce import parse_override
    from groundstation.recording.sessions import run_recorder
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
        overrides=dict(parse_override(item) for item in args.override),
        reopen_after_s=args.reopen_after or None,
    )


def _replay(args: argparse.Namespace) -> int:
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


def _analyze(args: argparse.Namespace) -> int:
    from groundstation.analysis.analyze import run_analyze

    return run_analyze(args.files, out_dir=args.out, rerun=args.rerun)


def _experiment(args: argparse.Namespace) -> int:
    from drone.heap import bound_heap
    from groundstation.experiments.report import run_experiment

    bound_heap()  # the missions run here or in workers set the same way (drone/heap.py)

    return run_experiment(
        args.name,
        out_dir=args.out,
        seeds=args.seeds,
        workers=args.workers,
        quick=args.quick,
        scheduler=args.scheduler,
    )


def _recover(args: argparse.Namespace) -> int:
    from groundstation.recording.recover import run_recover

    return run_recover(args.source, args.target)


def _certs(args: argparse.Namespace) -> int:
    from groundstation.secure import run_certs

    return run_certs(
        args.dir,
        mission=args.mission,
        drone=args.drone,
        beacons=args.beacons,
        endpoint=args.endpoint,
        relay=args.relay,
    )


def _command(args: argparse.Namespace) -> int:
    from groundstation.command import resolve_target, run_command
    from shared.session import zenoh_options_from_args

    target = resolve_target(args.scenario, args.mission, args.drone)
    return run_command(args.name, target, zenoh_options_from_args(args), args.timeout)


def _status(args: argparse.Namespace) -> int:
    from groundstation.command import resolve_target
    from groundstation.status import run_status
    from shared.session import zenoh_options_from_args

    target = resolve_target(args.scenario, args.mission, args.drone)
    if not args.rate > 0:
        from groundstation.command import TargetError

        raise TargetError(f"--rate {args.rate:g}: must be > 0")
    return run_status(
        target,
        zenoh_options_from_args(args),
        once=args.once,
        as_json=args.json,
        rate_hz=args.rate,
        timeout_s=args.timeout,
    )


def _add_target_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("which drone")
    group.add_argument("--scenario", type=Path, default=None, help="the mission's scenario file")
    group.add_argument("--mission", default=None, help="mission name (instead of --scenario)")
    group.add_argument("--drone", default=None, help="drone id (default: the scenario's, or d1)")


def _operator_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from drone.core import COMMANDS
    from shared.session import add_zenoh_arguments

    command = sub.add_parser(
        "command",
        help="send start, hold, resume, land or abort to the drone",
        description="Send one command to the drone and print the mode it answers with."
        " Exit 0 if the drone accepted it, 1 if it refused it or did not answer.",
    )
    command.add_argument("name", choices=COMMANDS, metavar="|".join(COMMANDS))
    _add_target_arguments(command)
    command.add_argument(
        "--timeout", type=float, default=5.0, metavar="S", help="wait S seconds for the answer"
    )
    add_zenoh_arguments(command)
    command.set_defaults(func=_command)

    status = sub.add_parser(
        "status",
        help="a live view of the drone and its beacons",
        description="Watch the mission: the drone's mode, pose, estimate and drop counts,"
        " and each beacon's liveliness and last RSSI. Ctrl-C ends it.",
    )
    _add_target_arguments(status)
    status.add_argument("--once", action="store_true", help="print one snapshot and exit")
    status.add_argument("--json", action="store_true", help="with --once: one JSON object")
    status.add_argument(
        "--rate", type=float, default=4.0, metavar="HZ", help="refreshes a second (default 4)"
    )
    status.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="with --once: give up (exit 1) if the drone is not heard within S seconds",
    )
    add_zenoh_arguments(status)
    status.set_defaults(func=_status)


def _mission_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sim = sub.add_parser("simulate", help="the whole mission in one process, deterministic")
    sim.add_argument(
        "scenario", type=Path, help="scenario TOML file, or a recording (.mcap) to fly again"
    )
    sim.add_argument("--strategy", default=None, help="strategy instead of the scenario's")
    sim.add_argument("--seed", type=int, default=None, help="seed instead of the scenario's")
    sim.add_argument("--json", action="store_true", help="print only the JSON result")
    sim.set_defaults(func=_simulate)

    run = sub.add_parser("run", help="the mission as separate processes over Zenoh")
    run.add_argument(
        "scenario", type=Path, help="scenario TOML file, or a recording (.mcap) to fly again"
    )
    run.add_argument(
        "--time-scale",
        type=float,
        default=None,
        metavar="S",
        help="mission time runs S times wall time (default 1, or the recording's)",
    )
    run.add_argument("--out", type=Path, default=Path("logs"), help="folder for the MCAP file")
    run.add_argument("--json", action="store_true", help="print only the JSON result")
    run.add_argument("--strategy", default=None, help="strategy instead of the scenario's")
    run.add_argument("--seed", type=int, default=None, help="seed instead of the scenario's")
    run.add_argument(
        "--beacons-per-process",
        type=int,
        default=None,
        metavar="K",
        help="host K beacons per process (default 1)",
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
    run.add_argument(
        "--live",
        type=int,
        default=None,
        metavar="PORT",
        help="serve the mission live to Foxglove on ws://127.0.0.1:PORT",
    )
    run.set_defaults(func=_run)


def _record_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from groundstation.recording.sinks import add_sink_arguments
    from shared.clock import add_clock_arguments
    from shared.lifecycle import add_lifecycle_arguments
    from shared.session import add_zenoh_arguments

    record = sub.add_parser("record", help="record a mission's key space to MCAP")
    record.add_argument("--mission", required=True, help="mission name")
    record.add_argument("--out", type=Path, required=True, help="MCAP file to write")
    record.add_argument("--scenario", type=Path, default=None, help="scenario (attached)")
    record.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a flag that changed the mission (e.g. strategy=paper), kept in the metadata",
    )
    record.add_argument(
        "--reopen-after",
        type=_non_negative,
        default=10.0,
        metavar="S",
        help="open the Zenoh session anew once it has heard no router or peer, or no"
        " sample while a drone is alive, for S seconds (default 10; 0: never)",
    )
    add_zenoh_arguments(record)
    add_clock_arguments(record)
    add_lifecycle_arguments(record)
    add_sink_arguments(record)
    record.set_defaults(func=_record)


def _recording_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from shared.session import add_zenoh_arguments

    _record_parser(sub)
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
    replay.set_defaults(func=_replay)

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
    analyze.set_defaults(func=_analyze)

    recover = sub.add_parser("recover", help="make a truncated recording whole and indexed")
    recover.add_argument("source", type=Path, metavar="IN", help="truncated MCAP file")
    recover.add_argument("target", type=Path, metavar="OUT", help="MCAP file to write")
    recover.set_defaults(func=_recover)


def _other_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    experiment = sub.add_parser(
        "experiment", help="regenerate the paper's evaluation (report + figures), both strategies"
    )
    experiment.add_argument(
        "name", metavar="NAME", help="table3, fig4, fig5, fig7, motion, noise, channel or all"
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
    experiment.set_defaults(func=_experiment)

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
        help="the router is the drone's relay (python -m drone.relay), not the ground station",
    )
    certs.set_defaults(func=_certs)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m groundstation",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _mission_parsers(sub)
    _operator_parsers(sub)
    _recording_parsers(sub)
    _other_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_main("", build_parser(), argv)
