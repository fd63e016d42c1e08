"""Real processes on real Zenoh for the integration tests, always cleaned up.

:class:`Harness` opens a hub session on a free loopback port (like the launcher), starts
``python -m beacon`` / ``python -m drone`` / ``python -m groundstation record`` children
that connect to it, each in its own process group, and at the end stops them all
(SIGINT, then SIGKILL of the group). :func:`children_of` finds the processes a launcher
started, by the ``--parent-pid`` flag it gives them.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

from shared import keys
from shared.clock import MissionClock
from shared.messages import DroneState, decode
from shared.session import ZenohOptions, free_loopback_port, loopback_endpoint, open_session

ROOT = Path(__file__).resolve().parent.parent

SMALL_SCENARIO = """
[mission]
name = "{name}"
duration_s = {duration}
seed = {seed}
dt_s = 0.1

[drone]
start = [0.0, 0.0]

[radio]
shadowing_sigma_db = 0.0
rate_hz = 10.0

[targets]
count = {count}
area = [0.0, 0.0, 6.0, 6.0]
"""


def write_scenario(
    path: Path, *, name: str = "t", count: int = 4, seed: int = 1, duration: float = 30.0
) -> Path:
    path.write_text(
        SMALL_SCENARIO.format(name=name, count=count, seed=seed, duration=duration),
        encoding="utf-8",
    )
    return path


def wait_for(what: str, check: Callable[[], Any], timeout_s: float, every_s: float = 0.02) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(every_s)


def run_module(
    module: str, *args: str, timeout_s: float = 120.0
) -> subprocess.CompletedProcess[str]:
    """``python -m module args…`` from the repository root to its end, output as text."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def kill_group(process: subprocess.Popen[bytes], grace_s: float = 5.0) -> None:
    """SIGINT to the child's group, then SIGKILL if it is still there after ``grace_s``."""
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(process.pid, signal.SIGINT)
            process.wait(grace_s)
    if process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(5)


def children_of(parent_pid: int) -> list[int]:
    """Pids of live processes started with ``--parent-pid parent_pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if stat.rsplit(")", 1)[-1].split()[0] == "Z":
            continue  # a zombie is dead, only not yet reaped
        for i, arg in enumerate(argv[:-1]):
            if arg == b"--parent-pid" and argv[i + 1] == str(parent_pid).encode():
                found.append(int(entry.name))
    return found


class Harness:
    """A hub session, a mission clock, and the children started on them.

    ``zenoh_extra``: further settings of the hub session; ``states``: the handler of its
    DroneState subscriber (the newest state only, by default).
    """

    def __init__(
        self,
        tmp_path: Path,
        mission: str,
        *,
        time_scale: float = 1.0,
        zenoh_extra: dict[str, object] | None = None,
        states: Any = None,
    ) -> None:
        self.tmp_path = tmp_path
        self.mission = mission
        self.endpoint = loopback_endpoint(free_loopback_port())
        self.clock = MissionClock.starting_in(0.5, time_scale)
        self.processes: list[subprocess.Popen[bytes]] = []
        self._session_cm = open_session(
            ZenohOptions(listen=(self.endpoint,), extra=dict(zenoh_extra or {}))
        )
        self.session: zenoh.Session = self._session_cm.__enter__()
        self._live = self.session.liveliness().declare_subscriber(
            keys.all_alive(mission), zenoh.handlers.FifoChannel(4096), history=True
        )
        self.alive: set[str] = set()
        self._states = self.session.declare_subscriber(
            keys.drone_state(mission, "d1"),
            zenoh.handlers.RingChannel(1) if states is None else states,
        )
        self.state: DroneState | None = None

    def spawn(
        self, module: str, *args: str, name: str, stdin: int = subprocess.DEVNULL
    ) -> subprocess.Popen[bytes]:
        argv = [
            sys.executable,
            "-m",
            module,
            *args,
            *self.clock.to_argv(),
            "--connect",
            self.endpoint,
        ]
        log = open(self.tmp_path / f"{name}.log", "wb")  # noqa: SIM115
        process = subprocess.Popen(
            argv,
            cwd=ROOT,
            stdin=stdin,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        log.close()
        self.processes.append(process)
        return process

    def log(self, name: str) -> str:
        return (self.tmp_path / f"{name}.log").read_text(errors="replace")

    def refresh(self) -> None:
        self._refresh_alive()
        newest = None
        while (sample := self._states.try_recv()) is not None:
            newest = sample
        if newest is not None:
            self.state = decode(DroneState, newest.payload.to_bytes())

    def _refresh_alive(self) -> None:
        while (sample := self._live.try_recv()) is not None:
            key = str(sample.key_expr)
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(key)
            else:
                self.alive.discard(key)

    def wait_alive(self, role: str, ids: Iterable[str], timeout_s: float = 30.0) -> None:
        wanted = {keys.alive(self.mission, role, i) for i in ids}

        def up() -> bool:
            self.refresh()
            return wanted <= self.alive

        wait_for(f"liveliness of {sorted(wanted)}", up, timeout_s)

    def wait_gone(self, role: str, ident: str, timeout_s: float = 10.0) -> None:
        key = keys.alive(self.mission, role, ident)

        def gone() -> bool:
            self.refresh()
            return key not in self.alive

        wait_for(f"{key} to go", gone, timeout_s)

    def wait_state(
        self, what: str, check: Callable[[DroneState], bool], timeout_s: float = 20.0
    ) -> DroneState:
        def ok() -> DroneState | None:
            self.refresh()
            return self.state if self.state is not None and check(self.state) else None

        result: DroneState = wait_for(what, ok, timeout_s)
        return result

    def close(self) -> None:
        for process in self.processes:
            kill_group(process)
        self._states.undeclare()
        self._live.undeclare()
        self._session_cm.__exit__(None, None, None)
