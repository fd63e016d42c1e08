"""What a launch shows and keeps: messages and the status line on the terminal, the
mission's summary, the launcher's hub session, the liveliness tokens it waits for and the
files of one mission."""

from __future__ import annotations

import contextlib
import sys
from datetime import UTC, datetime
from pathlib import Path

import zenoh

from groundstation.recording.readback import RecordingFacts
from shared.errors import RangecoverError
from shared.keys import alive_of_key, drone_state
from shared.messages import DroneState
from shared.result import MissionResult
from shared.session import (
    SessionConfigError,
    ZenohOptions,
    free_loopback_port,
    loopback_endpoint,
    open_session,
)

Subscriber = zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]]
"""A subscriber whose samples are taken with ``try_recv`` (a FIFO or ring channel)."""


class Tokens:
    """The mission's liveliness tokens alive so far, as heard on ``live``."""

    def __init__(self, mission: str, live: Subscriber) -> None:
        self.mission = mission
        self.live = live
        self.alive: set[str] = set()

    def drain(self) -> None:
        """Take every liveliness change waiting (put: up, delete: down)."""
        while (sample := self.live.try_recv()) is not None:
            key = str(sample.key_expr)
            if alive_of_key(self.mission, key) is None:
                continue
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(key)
            else:
                self.alive.discard(key)


class LaunchArgumentError(RangecoverError):
    """A launcher argument breaks a rule (bad input: exit code 2)."""

    def __init__(self, what: str, value: object, rule: str) -> None:
        super().__init__(f"{what} = {value!r}: {rule}")


class LaunchError(RangecoverError):
    """The mission's processes could not be started or kept running."""

    def __init__(self, what: str, reason: str) -> None:
        self.what = what
        super().__init__(f"{what}: {reason}")


class Say:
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


def report_dir(mcap: Path) -> Path:
    return mcap.with_name(f"{mcap.stem}-report")


def not_the_drones(mission: str, drone: str, why: str) -> str:
    """The failure of a mission whose drone state key holds another session's states."""
    return (
        f"the states on {drone_state(mission, drone)} are not all the drone's ({why}):"
        " another session puts states there (on an open network any can; under the secure"
        " profile only the drone's certificate may), so no result of this mission is the"
        " drone's"
    )


def status_text(state: DroneState, half_fov_tan: float) -> str:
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


def summary(mission: str, r: MissionResult, info: RecordingFacts, mcap: Path, logs: Path) -> str:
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


def open_hub(stack: contextlib.ExitStack) -> tuple[zenoh.Session, str]:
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


def reserve_paths(out_dir: Path, mission: str) -> tuple[Path, Path]:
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
