"""``python -m groundstation run``: a whole mission as separate OS processes over Zenoh.

    launcher (Zenoh peer listening on tcp/127.0.0.1:<free port>)
      ├── recorder   python -m groundstation record …   (started first, waited for)
      ├── beacons    python -m beacon --ids …           (one process per K beacons)
      └── drone      python -m drone …

How the processes find each other: the launcher's session listens on a loopback port
the system picks; every child is a peer that connects there and listens on a loopback
port of its own, and gossip scouting links the peers directly (multicast scouting is
off). Two missions on one machine have different ports and never meet.

Every child gets the same mission clock (``--epoch-ns``, ``--time-scale``). The epoch is
set a little ahead, so that all the processes are up and ``start`` reaches the drone
before mission time 0; then the run begins exactly like ``simulate``. The launcher waits
for every liveliness token (naming the missing ones on a timeout), sends ``start``,
shows a status line from the drone's state (stderr, when it is a terminal), and ends the
mission when the drone reports its goal (and a state after it) or ``duration_s`` has
passed since the start — as ``simulate`` does, a group seen walking (FOLLOWING) is flown
to ``duration_s`` even once hovered over: it may walk on. States that cannot all be the
drone's (span.OneWriter) fail the mission. It stops the beacons and the drone with
SIGINT, then the recorder, and prints the result read back from the MCAP file.

No process is left behind: a child that dies ends the mission (the others are stopped
and the exit code is 1); SIGINT/SIGTERM to the launcher stop everything the same way;
and each child has ``--parent-pid``, so it stops by itself if the launcher is killed.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from drone.core import Mode
from groundstation.command import CommandError, send_command
from groundstation.launch_io import (
    LaunchArgumentError,
    LaunchError,
    Say,
    Subscriber,
    Tokens,
    not_the_drones,
    open_hub,
    report_dir,
    reserve_paths,
    status_text,
    summary,
)
from groundstation.processes import Child, stop_all
from groundstation.recording.readback import read_mission
from groundstation.recording.span import OneWriter
from groundstation.sitl import SitlPaths, sitl_of_flag
from groundstation.sitl_launch import land_and_wait, start_sitl_for
from shared.clock import NS_PER_S, MissionClock
from shared.errors import MessageError, RangecoverError
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.keys import alive, all_alive, drone_state
from shared.lifecycle import stop_on_signals
from shared.messages import DroneState, decode
from shared.result import MissionResult, result_json
from shared.scenario import Scenario, load_scenario
from shared.session import ZenohOptions

RECORDER_ID = "recorder"


@dataclass(frozen=True)
class LaunchTimings:
    """Wall-clock allowances of a launch, in seconds."""

    ready_timeout_s: float = 60.0
    lead_s: float | None = None
    """Wall seconds from launch to mission time 0; None: 1.5 s + 0.15 s per process."""
    stop_timeout_s: float = 5.0
    stall_timeout_s: float = 10.0
    """A drone silent for this long (wall) ends the mission as failed."""


def run_mission(
    scenario_path: str | Path,
    time_scale: float = 1.0,
    out_dir: Path = Path("logs"),
    json_only: bool = False,
    strategy: str | None = None,
    seed: int | None = None,
    beacons_per_process: int = 1,
    *,
    timings: LaunchTimings | None = None,
    report: bool = False,
    vehicle: str | None = None,
    live_port: int | None = None,
) -> int:
    """Run the mission of ``scenario_path``; 0 if it reached its goal, 1 if not.

    With ``report``, the recording is also analysed into ``<file stem>-report/``
    beside it (metrics, Markdown report, plots), as ``analyze`` would."""
    scenario = load_scenario(scenario_path, seed)
    if not (math.isfinite(time_scale) and time_scale > 0):
        raise LaunchArgumentError("--time-scale", time_scale, "must be a finite number > 0")
    if beacons_per_process < 1:
        raise LaunchArgumentError("--beacons-per-process", beacons_per_process, "must be >= 1")
    strategy_name = strategy or scenario.drone.strategy
    _check_strategy(scenario, strategy_name, strategy is not None)
    launch = Launch(
        scenario,
        Path(scenario_path),
        time_scale=time_scale,
        out_dir=Path(out_dir),
        strategy=strategy,
        seed=seed,
        beacons_per_process=beacons_per_process,
        timings=timings or LaunchTimings(),
        say=Say(json_only),
        report=report,
    )
    if vehicle is not None:
        launch.sitl = sitl_of_flag(vehicle)
    launch.live_port = live_port
    return launch.run(json_only)


def _check_strategy(scenario: Scenario, name: str, from_flag: bool) -> None:
    from drone.strategies import make_strategy

    make_strategy(name, scenario, "--strategy" if from_flag else "[drone] strategy")


class Launch:
    """One local mission: its children, its session, its clock and its files."""

    def __init__(
        self,
        scenario: Scenario,
        scenario_path: Path,
        *,
        time_scale: float,
        out_dir: Path,
        strategy: str | None,
        seed: int | None,
        beacons_per_process: int,
        timings: LaunchTimings,
        say: Say,
        report: bool = False,
    ) -> None:
        self.report = report
        self.scenario = scenario
        self.scenario_path = scenario_path
        self.mission = scenario.mission.name
        self.drone = scenario.drone.id
        self.time_scale = time_scale
        self.strategy = strategy
        self.strategy_name = strategy or scenario.drone.strategy
        self.seed = seed
        self.timings = timings
        self.say = say
        ids = scenario.beacon_ids()
        k = beacons_per_process
        self.groups = [ids[i : i + k] for i in range(0, len(ids), k)]
        self.mcap_path, self.log_dir = reserve_paths(out_dir, self.mission)
        self.children: list[Child] = []
        self.live_port: int | None = None
        """Serve the recording live to Foxglove on this loopback port (``run --live``)."""
        self.stop = threading.Event()
        self.failure: str | None = None
        self.heard = OneWriter(round(scenario.mission.dt_s * NS_PER_S))  # the drone's states
        self.sitl: SitlPaths | None = None
        """``--vehicle sitl``: the drone flies ArduCopter SITL started here."""
        self.drone_extra: list[str] = []

    def _write_report(self, json_only: bool) -> None:
        """Analyse the recording beside it; a failed analysis is said, not fatal."""
        from groundstation.analysis.analyze import REPORT_FILE, analyze_file

        out = report_dir(self.mcap_path)
        try:
            analyze_file(self.mcap_path, out)
        except RangecoverError as exc:
            self.say.error(f"no report: {exc}")
            return
        if not json_only:
            print(f"  report: {out / REPORT_FILE}")

    # -- the whole run -------------------------------------------------------------------
    def run(self, json_only: bool) -> int:
        processes = 2 + len(self.groups)
        lead = self.timings.lead_s
        if lead is None:
            lead = 1.5 + 0.15 * processes
        clock = MissionClock.starting_in(lead, self.time_scale)
        code = EXIT_GOAL_FAILED
        with stop_on_signals(self.stop), contextlib.ExitStack() as stack:
            stack.callback(self.say.done)
            stack.callback(self._stop_children)  # also if the hub cannot be opened
            session, hub = open_hub(stack)
            if self.sitl is not None:  # stopped after the drone
                self.drone_extra = self._start_sitl(stack)
            # Children stop while the hub is still up (the stack unwinds in reverse).
            stack.callback(self._stop_children)
            child_zenoh = ZenohOptions(connect=(hub,)).to_argv()
            code = self._supervise(session, clock, child_zenoh)
        if self.failure is not None:
            self.say.error(self.failure)
            self.say.error(f"logs of the processes: {self.log_dir}")
        return self._report(code, json_only)

    def _supervise(self, session: zenoh.Session, clock: MissionClock, zargs: list[str]) -> int:
        with (
            session.liveliness().declare_subscriber(
                all_alive(self.mission), zenoh.handlers.FifoChannel(1 << 14), history=True
            ) as live,
            session.declare_subscriber(
                drone_state(self.mission, self.drone), zenoh.handlers.RingChannel(16)
            ) as states,
        ):
            return self._mission(session, clock, zargs, Tokens(self.mission, live), states)

    def _mission(
        self,
        session: zenoh.Session,
        clock: MissionClock,
        zargs: list[str],
        tokens: Tokens,
        states: Subscriber,
    ) -> int:
        common = [*clock.to_argv(), *zargs]
        scenario_args = ["--scenario", str(self.scenario_path)]
        if self.seed is not None:
            scenario_args += ["--seed", str(self.seed)]
        t0 = time.monotonic()

        record = ["record", "--mission", self.mission, "--out", str(self.mcap_path)]
        for key, value in self._overrides().items():
            record += ["--override", f"{key}={value}"]
        if self.live_port is not None:
            record += ["--live", str(self.live_port)]
            self.say.line(f"Foxglove live: ws://127.0.0.1:{self.live_port}")
        self._spawn("recorder", "groundstation", [*record, *scenario_args[:2], *common])
        if not self._wait_tokens(tokens, {alive(self.mission, "recorder", RECORDER_ID)}):
            return EXIT_GOAL_FAILED
        expected = {alive(self.mission, "drone", self.drone)}
        for group in self.groups:
            name = f"beacon-{group[0]}" if len(group) == 1 else f"beacons-{group[0]}-{group[-1]}"
            self._spawn(name, "beacon", [*scenario_args, "--ids", ",".join(group), *common])
            expected |= {alive(self.mission, "beacon", b) for b in group}
        drone_args = [*scenario_args, *common]
        if self.strategy is not None:
            drone_args += ["--strategy", self.strategy]
        drone_args += self.drone_extra
        self._spawn("drone", "drone", drone_args)
        if not self._wait_tokens(tokens, expected):
            return EXIT_GOAL_FAILED
        ready_s = time.monotonic() - t0
        self.say.line(
            f"mission {self.mission}: {len(self.children)} processes up in {ready_s:.1f} s"
            f" (time scale {self.time_scale:g}, {len(expected) - 1} beacons); recording to"
            f" {self.mcap_path}"
        )
        try:
            reply = send_command(session, self.mission, self.drone, "start")
        except CommandError as exc:
            self.failure = str(exc)
            return EXIT_GOAL_FAILED
        if not reply.ok:
            self.failure = f"the drone refused start: {reply.error}"
            return EXIT_GOAL_FAILED
        late = clock.now_s()
        if late > 0:
            self.say.line(f"start reached the drone {late:.2f} s after mission time 0")
        return self._follow(session, tokens, states, clock)

    def _follow(
        self, session: zenoh.Session, tokens: Tokens, states: Subscriber, clock: MissionClock
    ) -> int:
        duration_ns = round(self.scenario.mission.duration_s * 1e9)
        half_fov_tan = math.tan(self.scenario.drone.camera_fov_rad / 2)
        start_ns = goal_ns = None
        last_mode, last_heard, mobile = "", time.monotonic(), False
        while not self.stop.wait(0.05):
            if self._child_died():
                return EXIT_GOAL_FAILED
            tokens.drain()
            newest: DroneState | None = None
            while (sample := states.try_recv()) is not None:
                try:
                    newest = decode(DroneState, payload := sample.payload.to_bytes())
                except MessageError:
                    continue
                self.heard.add(newest.stamp_ns, newest.seq, payload, clock.stamp_ns())
                # Every state, not a batch's newest: the start, each mode and a walk seen.
                if start_ns is None and newest.mode != Mode.IDLE:
                    start_ns = newest.stamp_ns
                if newest.mode != last_mode:
                    self.say.line(f"  t = {newest.stamp_ns / 1e9:7.1f} s  mode {newest.mode}")
                    last_mode = newest.mode
                mobile = mobile or newest.mode == Mode.FOLLOWING
            if self.heard.problem is not None:
                self.failure = not_the_drones(self.mission, self.drone, self.heard.problem)
                return EXIT_GOAL_FAILED
            now = time.monotonic()
            if newest is None:
                if now - last_heard > self.timings.stall_timeout_s:
                    limit = self.timings.stall_timeout_s
                    self.failure = f"no state from drone {self.drone} for {limit:g} s (wall)"
                    return EXIT_GOAL_FAILED
                continue
            last_heard = now
            self.say.status(status_text(newest, half_fov_tan))
            done = start_ns is not None and newest.stamp_ns - start_ns >= duration_ns
            if newest.goal_reached and (done or not mobile):
                # Taken at a later state: the drone's own contradict a stranger's by then.
                if goal_ns is not None and newest.stamp_ns > goal_ns:
                    return self._land_sitl(session) if self.sitl is not None else EXIT_OK
                goal_ns = newest.stamp_ns if goal_ns is None else goal_ns
                continue
            goal_ns = None
            if done:
                return EXIT_OK if newest.mode == Mode.FOLLOWING else EXIT_GOAL_FAILED
        self.failure = "interrupted"
        return EXIT_GOAL_FAILED

    # -- SITL ----------------------------------------------------------------------------
    def _start_sitl(self, stack: contextlib.ExitStack) -> list[str]:
        assert self.sitl is not None
        return start_sitl_for(
            self.sitl, stack, self.scenario, self.time_scale, self.log_dir, self.say.line
        )

    def _land_sitl(self, session: zenoh.Session) -> int:
        self.failure = land_and_wait(
            session,
            self.mission,
            self.drone,
            self.timings.stall_timeout_s,
            self.stop,
            self.say.line,
        )
        return EXIT_OK if self.failure is None else EXIT_GOAL_FAILED

    def _overrides(self) -> dict[str, str]:
        """The flags that change the mission, for the recording's metadata."""
        given = {
            "strategy": self.strategy,
            "seed": self.seed,
            "time_scale": self.time_scale,
            "beacons_per_process": max(len(g) for g in self.groups) if self.groups else None,
        }
        return {k: str(v) for k, v in given.items() if v is not None}

    # -- children ------------------------------------------------------------------------
    def _spawn(self, name: str, module: str, args: list[str]) -> Child:
        log = self.log_dir / f"{name}.log"
        try:
            child = Child.start(name, module, args, log)
        except OSError as exc:
            raise LaunchError(name, f"cannot be started: {exc}") from None
        self.children.append(child)
        return child

    def _child_died(self) -> bool:
        for child in self.children:
            code = child.exited()
            if code is not None:
                tail = child.log_tail()
                self.failure = (
                    f"process {child.name} (pid {child.pid}) exited with code {code};"
                    f" the mission is stopped. Last lines of {child.log_path}:\n{tail}"
                )
                return True
        return False

    def _stop_children(self) -> None:
        """The beacons and the drone first, then the recorder (so it records their end).
        Idempotent."""
        children, self.children = self.children, []
        recorder = [c for c in children if c.name == "recorder"]
        others = [c for c in children if c.name != "recorder"]
        stop_all(others, self.timings.stop_timeout_s)
        # Samples still in flight reach the recorder within milliseconds on loopback.
        time.sleep(0.2)
        stop_all(recorder, max(self.timings.stop_timeout_s, 10.0))

    def _wait_tokens(self, tokens: Tokens, expected: set[str]) -> bool:
        deadline = time.monotonic() + self.timings.ready_timeout_s
        while not expected <= tokens.alive:
            if self._child_died():
                return False
            if time.monotonic() > deadline:
                missing = sorted("/".join(k.rsplit("/", 2)[-2:]) for k in expected - tokens.alive)
                shown = ", ".join(missing[:20]) + (" …" if len(missing) > 20 else "")
                self.failure = (
                    f"not up after {self.timings.ready_timeout_s:g} s: {shown}"
                    f" ({len(missing)} of {len(expected)} liveliness tokens missing)"
                )
                return False
            if self.stop.wait(0.02):
                self.failure = "interrupted"
                return False
            tokens.drain()
        return True

    # -- the result ----------------------------------------------------------------------
    def _report(self, code: int, json_only: bool) -> int:
        if not self.mcap_path.exists():
            self.say.error(f"no recording was written ({self.mcap_path})")
            return EXIT_GOAL_FAILED
        result: MissionResult | None
        try:
            result, info = read_mission(
                self.mcap_path,
                self.mission,
                self.drone,
                duration_s=self.scenario.mission.duration_s,
                period_s=self.scenario.mission.dt_s,
                camera_fov_rad=self.scenario.drone.camera_fov_rad,
                strategy=self.strategy_name,
                heard_second_writer=self.heard.problem,
            )
        except RangecoverError as exc:
            self.say.error(str(exc))
            return EXIT_GOAL_FAILED
        if result is None:
            self.say.error(f"the recording {self.mcap_path} holds no started mission")
            return EXIT_GOAL_FAILED
        if json_only:
            print(result_json(result))
        else:
            print(summary(self.mission, result, info, self.mcap_path, self.log_dir))
        if self.report:
            self._write_report(json_only)
        if info.second_writer is not None and self.failure is None:
            self.failure = not_the_drones(self.mission, self.drone, info.second_writer)
            self.say.error(self.failure)
        if self.failure is not None:
            return EXIT_GOAL_FAILED
        if code == EXIT_OK and not (result.converged or info.last_mode == Mode.FOLLOWING):
            # The drone said goal (or its follow time is up) but the recording does not
            # hold it: the exit code follows the result printed above.
            self.say.error(
                f"the recording says the goal was not reached (ended at"
                f" {result.final_time_s:g} s in mode {info.last_mode}); see {self.log_dir}"
            )
            return EXIT_GOAL_FAILED
        return code
