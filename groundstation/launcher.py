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
mission when the drone reports its goal or ``duration_s`` has passed since the start.
It stops the beacons and the drone with SIGINT, then the recorder, reads the MCAP file
back with the official reader and prints the result.

No process is left behind: a child that dies ends the mission (the others are stopped
and the exit code is 1); SIGINT/SIGTERM to the launcher stop everything the same way;
and each child has ``--parent-pid``, so it stops by itself if the launcher is killed.
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import zenoh

from drone.core import Mode
from groundstation.command import CommandError, send_command
from groundstation.processes import Child, stop_all
from groundstation.recording.readback import Recording, read_mission
from groundstation.sitl import SitlPaths, sitl_of_flag
from groundstation.sitl_launch import land_and_wait, start_sitl_for
from shared.clock import MissionClock
from shared.errors import MessageError, RangecoverError
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.keys import alive, alive_of_key, all_alive, drone_state
from shared.lifecycle import stop_on_signals
from shared.messages import DroneState, decode
from shared.result import MissionResult, result_json
from shared.scenario import Scenario, load_scenario
from shared.session import (
    SessionConfigError,
    ZenohOptions,
    free_loopback_port,
    loopback_endpoint,
    open_session,
)

RECORDER_ID = "recorder"


class LaunchError(RangecoverError):
    """The mission's processes could not be started or kept running."""

    def __init__(self, what: str, reason: str) -> None:
        self.what = what
        super().__init__(f"{what}: {reason}")


class LaunchArgumentError(RangecoverError):
    """A launcher argument breaks a rule (bad input: exit code 2)."""

    def __init__(self, what: str, value: object, rule: str) -> None:
        super().__init__(f"{what} = {value!r}: {rule}")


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
        say=_Say(json_only),
        report=report,
    )
    if vehicle is not None:
        launch.sitl = sitl_of_flag(vehicle)
    return launch.run(json_only)


def _check_strategy(scenario: Scenario, name: str, from_flag: bool) -> None:
    from drone.strategies import make_strategy

    make_strategy(name, scenario, "--strategy" if from_flag else "[drone] strategy")


class _Say:
    """Messages to the person at the terminal (stderr); a status line on a TTY."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._status = False

    def _clear_status(self) -> None:
        if self._status:
            sys.stderr.write("\r\033[K")
            self._status = False

    def line(self, text: str) -> None:
        self._clear_status()
        if not self.quiet:
            print(text, file=sys.stderr, flush=True)

    def error(self, text: str) -> None:
        self._clear_status()
        print(f"error: {text}", file=sys.stderr, flush=True)

    def status(self, text: str) -> None:
        if self.tty and not self.quiet:
            sys.stderr.write("\r\033[K" + text)
            sys.stderr.flush()
            self._status = True

    def done(self) -> None:
        if self._status:
            sys.stderr.write("\n")
            self._status = False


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
        say: _Say,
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
        self.mcap_path, self.log_dir = _reserve_paths(out_dir, self.mission)
        self.children: list[Child] = []
        self.stop = threading.Event()
        self.failure: str | None = None
        self.sitl: SitlPaths | None = None
        """``--vehicle sitl``: the drone flies ArduCopter SITL started here."""
        self.drone_extra: list[str] = []

    def _write_report(self, json_only: bool) -> None:
        """Analyse the recording beside it; a failed analysis is said, not fatal."""
        from groundstation.analysis.analyze import REPORT_FILE, analyze_file

        out = _report_dir(self.mcap_path)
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
            session, hub = _open_hub(stack)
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
        live = session.liveliness().declare_subscriber(
            all_alive(self.mission), zenoh.handlers.FifoChannel(1 << 14), history=True
        )
        states = session.declare_subscriber(
            drone_state(self.mission, self.drone), zenoh.handlers.RingChannel(16)
        )
        try:
            return self._mission(session, clock, zargs, live, states)
        finally:
            live.undeclare()
            states.undeclare()

    def _mission(
        self,
        session: zenoh.Session,
        clock: MissionClock,
        zargs: list[str],
        live: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]],
        states: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]],
    ) -> int:
        common = [*clock.to_argv(), *zargs]
        scenario_args = ["--scenario", str(self.scenario_path)]
        if self.seed is not None:
            scenario_args += ["--seed", str(self.seed)]
        alive_now: set[str] = set()
        t0 = time.monotonic()

        record = ["record", "--mission", self.mission, "--out", str(self.mcap_path)]
        self._spawn("recorder", "groundstation", [*record, *scenario_args[:2], *common])
        if not self._wait_tokens(live, alive_now, {alive(self.mission, "recorder", RECORDER_ID)}):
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
        if not self._wait_tokens(live, alive_now, expected):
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
        return self._follow(session, clock, live, alive_now, states)

    def _follow(
        self,
        session: zenoh.Session,
        clock: MissionClock,
        live: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]],
        alive_now: set[str],
        states: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]],
    ) -> int:
        duration_ns = round(self.scenario.mission.duration_s * 1e9)
        half_fov_tan = math.tan(self.scenario.drone.camera_fov_rad / 2)
        start_ns: int | None = None
        last_mode = ""
        last_heard = time.monotonic()
        while not self.stop.wait(0.05):
            if self._child_died():
                return EXIT_GOAL_FAILED
            self._drain_liveliness(live, alive_now)
            newest: DroneState | None = None
            while (sample := states.try_recv()) is not None:
                try:
                    newest = decode(DroneState, sample.payload.to_bytes())
                except MessageError:
                    continue
            now = time.monotonic()
            if newest is None:
                if now - last_heard > self.timings.stall_timeout_s:
                    self.failure = (
                        f"no state from drone {self.drone} for"
                        f" {self.timings.stall_timeout_s:g} s (wall)"
                    )
                    return EXIT_GOAL_FAILED
                continue
            last_heard = now
            if start_ns is None and newest.mode != "IDLE":
                start_ns = newest.stamp_ns
            if newest.mode != last_mode:
                self.say.line(f"  t = {newest.stamp_ns / 1e9:7.1f} s  mode {newest.mode}")
                last_mode = newest.mode
            self.say.status(_status_text(newest, half_fov_tan))
            if newest.goal_reached:
                return self._land_sitl(session) if self.sitl is not None else EXIT_OK
            if start_ns is not None and newest.stamp_ns - start_ns >= duration_ns:
                return EXIT_OK if newest.mode == "FOLLOWING" else EXIT_GOAL_FAILED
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

    def _wait_tokens(
        self,
        live: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]],
        alive_now: set[str],
        expected: set[str],
    ) -> bool:
        deadline = time.monotonic() + self.timings.ready_timeout_s
        while not expected <= alive_now:
            if self._child_died():
                return False
            if time.monotonic() > deadline:
                missing = sorted("/".join(k.rsplit("/", 2)[-2:]) for k in expected - alive_now)
                shown = ", ".join(missing[:20]) + (" …" if len(missing) > 20 else "")
                self.failure = (
                    f"not up after {self.timings.ready_timeout_s:g} s: {shown}"
                    f" ({len(missing)} of {len(expected)} liveliness tokens missing)"
                )
                return False
            if self.stop.wait(0.02):
                self.failure = "interrupted"
                return False
            self._drain_liveliness(live, alive_now)
        return True

    def _drain_liveliness(
        self, live: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]], alive_now: set[str]
    ) -> None:
        while (sample := live.try_recv()) is not None:
            key = str(sample.key_expr)
            if alive_of_key(self.mission, key) is None:
                continue
            if sample.kind == zenoh.SampleKind.PUT:
                alive_now.add(key)
            else:
                alive_now.discard(key)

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
                camera_fov_rad=self.scenario.drone.camera_fov_rad,
                strategy=self.strategy_name,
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
            print(_summary(self.mission, result, info, self.mcap_path, self.log_dir))
        if self.report:
            self._write_report(json_only)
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


def _report_dir(mcap: Path) -> Path:
    return mcap.with_name(f"{mcap.stem}-report")


def _status_text(state: DroneState, half_fov_tan: float) -> str:
    """One line: mission time, mode, farthest beacon, max range and coverage: the camera
    footprint radius z·tan(φ/2) at the current altitude, and whether the estimated
    farthest range fits in it."""
    far = state.farthest or "-"
    footprint = state.position[2] * half_fov_tan
    rng = "-" if state.max_range_m is None else f"{state.max_range_m:5.2f} m"
    cover = "-"
    if state.max_range_m is not None:
        cover = "all" if state.max_range_m <= footprint else "not all"
    return (
        f"t {state.stamp_ns / 1e9:7.1f} s | {state.mode:<10} | farthest {far:<6} | max range"
        f" {rng} | footprint {footprint:4.2f} m at z {state.position[2]:4.1f} m: {cover} in"
        f" view | beacons {state.beacons}"
    )


def _summary(mission: str, r: MissionResult, info: Recording, mcap: Path, logs: Path) -> str:
    x, y, z = r.final_position
    cx, cy = r.optimal_center
    lost = sum(info.seq_gaps.values())
    conv = f"{r.time_to_converge_s:.1f} s" if r.time_to_converge_s is not None else "-"
    return "\n".join(
        [
            f"mission {mission} (strategy {r.strategy}): goal reached"
            f" {'yes' if r.converged else 'no'}; converged after {conv};"
            f" ended at {r.final_time_s:.1f} s in mode {info.last_mode}",
            f"  drone at ({x:.2f}, {y:.2f}, {z:.2f}) m; largest distance to a target"
            f" {r.radius_m:.3f} m",
            f"  optimum (Welzl): centre ({cx:.2f}, {cy:.2f}), radius {r.optimal_radius_m:.3f} m;"
            f" ratio {r.ratio if r.ratio is None else round(r.ratio, 4)};"
            f" all targets in view: {'yes' if r.covered else 'no'}",
            f"  recording: {mcap} ({info.messages} messages on {len(info.topics)} topics,"
            f" {lost} RSSI samples missing by seq)",
            f"  process logs: {logs}",
        ]
    )


def _open_hub(stack: contextlib.ExitStack) -> tuple[zenoh.Session, str]:
    """The launcher's session, listening on a free loopback port (retried: another
    program may take the port between the check and the listen)."""
    for attempt in range(5):
        hub = loopback_endpoint(free_loopback_port())
        try:
            session = stack.enter_context(open_session(ZenohOptions(listen=(hub,))))
        except SessionConfigError:
            if attempt == 4:
                raise
            continue
        return session, hub
    raise AssertionError("unreachable")


def _reserve_paths(out_dir: Path, mission: str) -> tuple[Path, Path]:
    """``<out>/<mission>-<UTC stamp>.mcap`` and a folder for the process logs beside it;
    the folder is made atomically, so two launches never share a name."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LaunchArgumentError(
            "--out", str(out_dir), f"cannot be made: {exc.strerror}"
        ) from None
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    for n in range(1, 1000):
        base = f"{mission}-{stamp}" if n == 1 else f"{mission}-{stamp}-{n}"
        log_dir = out_dir / f"{base}.logs"
        try:
            log_dir.mkdir()
        except FileExistsError:
            continue
        except OSError as exc:
            raise LaunchArgumentError(
                "--out", str(out_dir), f"not writable: {exc.strerror}"
            ) from None
        return out_dir / f"{base}.mcap", log_dir
    raise LaunchArgumentError("--out", str(out_dir), "no free file name for this mission")
