"""What ``bench sitl`` (bench/sitl_bench.py) watches and reads back of a flight besides
the launcher's printed result: the CPU its processes use while it runs (Linux /proc);
the drone's and the autopilot's modes as they arrive on Zenoh; what a mission leaves in
its output folder (the recording's DroneStates and LOCAL_POSITION_NEDs, the drone's log)
and its approach to the goal in those DroneStates."""

from __future__ import annotations

import json
import math
import os
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh
from mcap.reader import make_reader

from drone.mavlink_vehicle import ALTITUDE_TOL_M, POSITION_TOL_M
from shared import keys
from shared.messages import AutopilotHeartbeat, AutopilotLocalPosition, DroneState, decode


class CpuWatch:
    """CPU seconds of the mission's processes, sampled every ``every_s`` (Linux /proc):
    the drone's main thread (its control loop), the whole drone, SITL, the setpoint
    sender; each sample stamped on the wall clock (Unix ns). Empty elsewhere."""

    def __init__(self, root: int, every_s: float = 0.25) -> None:
        self.root = root
        self.every_s = every_s
        self.samples: list[tuple[int, dict[str, float]]] = []
        self.epoch_ns: int | None = None
        self._stop = threading.Event()
        self._tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _cpu(self, path: str) -> float:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / self._tick

    def _descendants(self) -> dict[int, list[str]]:
        parent: dict[int, int] = {}
        argv: dict[int, list[str]] = {}
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                parent[int(entry.name)] = int(
                    (entry / "stat").read_text().rsplit(")", 1)[1].split()[1]
                )
                argv[int(entry.name)] = (entry / "cmdline").read_bytes().decode().split("\0")
            except (OSError, ValueError, IndexError):
                continue
        mine = {self.root}
        grew = True
        while grew:
            grew = False
            for pid, ppid in parent.items():
                if ppid in mine and pid not in mine:
                    mine.add(pid)
                    grew = True
        return {pid: argv[pid] for pid in mine if pid in argv}

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                found = self._descendants()
            except OSError:
                return
            sample: dict[str, float] = {}
            for pid, args in found.items():
                try:
                    if args[1:3] == ["-m", "drone"]:
                        sample["drone"] = self._cpu(f"/proc/{pid}/stat")
                        sample["drone main thread"] = self._cpu(f"/proc/{pid}/task/{pid}/stat")
                        if self.epoch_ns is None and "--epoch-ns" in args:
                            self.epoch_ns = int(args[args.index("--epoch-ns") + 1])
                    elif "drone.setpoint_sender" in args:
                        sample["setpoint sender"] = self._cpu(f"/proc/{pid}/stat")
                    elif args[0].endswith("arducopter"):
                        sample["SITL"] = self._cpu(f"/proc/{pid}/stat")
                except (OSError, ValueError, IndexError):
                    continue
            if sample:
                self.samples.append((time.time_ns(), sample))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def used(self, name: str, from_ns: int, to_ns: int) -> float | None:
        """CPU seconds ``name`` used between two wall instants (the nearest samples)."""
        have = [(t, s[name]) for t, s in self.samples if name in s]
        if len(have) < 2:
            return None
        first = min(have, key=lambda h: abs(h[0] - from_ns))
        last = min(have, key=lambda h: abs(h[0] - to_ns))
        return last[1] - first[1] if last[0] > first[0] else None


def print_cpu(
    watch: CpuWatch, scale: float, start_ns: int, goal_ns: int, ticks: int, *, dt_s: float
) -> None:
    """CPU used from start to goal (mission ns): the drone's loop per tick (of ``dt_s``
    mission seconds), and in cores."""
    if watch.epoch_ns is None:
        return
    wall_from = watch.epoch_ns + round(start_ns / scale)
    wall_to = watch.epoch_ns + round(goal_ns / scale)
    wall_s = (wall_to - wall_from) / 1e9
    parts = []
    for name in ("drone main thread", "drone", "setpoint sender", "SITL"):
        used = watch.used(name, wall_from, wall_to)
        if used is not None and wall_s > 0:
            parts.append(f"{name} {used / wall_s:.2f}")
    main = watch.used("drone main thread", wall_from, wall_to)
    if main is not None and ticks > 0:
        per_tick_ms = main / ticks * 1e3
        need = per_tick_ms / 1e3 * scale / dt_s
        print(
            f"  the drone's loop: {per_tick_ms:.1f} ms CPU per tick run: all ticks at speed-up"
            f" {scale:g} need {need:.2f} of a core for it alone"
        )
    if parts:
        print(f"  CPU (cores) start -> goal: {', '.join(parts)}")


def print_cpu_failed(watch: CpuWatch, loop: str | None) -> None:
    """A mission that did not end: the CPU its processes used over their whole lives."""
    if not watch.samples:
        return
    last: dict[str, float] = {}
    for _t, sample in watch.samples:
        last |= sample
    used = ", ".join(f"{name} {cpu:.1f} s" for name, cpu in last.items())
    print(f"  CPU used (whole run): {used}")
    ticks = json.loads(loop)["ticks"] if loop else 0
    if ticks and "drone main thread" in last:
        print(
            f"  at most {last['drone main thread'] / ticks * 1e3:.0f} ms CPU per tick run"
            " (the drone's main thread, its start-up included)"
        )


@dataclass
class Approach:
    """A mission's DroneStates from start to goal (mission ns) against the optimum
    (``centre``) and the strategy's stop (the first state ASCENDING or HOVERING)."""

    start_ns: int
    goal_ns: int
    centre: list[float]
    flying: list[DroneState]
    stop: DroneState
    past: list[float]
    """Each state's distance from the stop, from the stop to the goal."""
    near_s: float
    """Mission seconds within 0.5 m of the centre until the goal."""
    last_out_ns: int
    """The last state beyond ``POSITION_TOL_M`` of the stop (else the stop)."""
    last_off_ns: int
    """The last state beyond ``ALTITUDE_TOL_M`` of the goal altitude (else the stop)."""

    @classmethod
    def of(
        cls, states: list[DroneState], start_ns: int, goal_ns: int, centre: list[float]
    ) -> Approach:
        flying = [s for s in states if start_ns <= s.stamp_ns <= goal_ns]
        dist = [math.dist(s.position[:2], centre) for s in flying]
        near = next((i for i, d in enumerate(dist) if d <= 0.5), len(dist) - 1)
        stop = next(s for s in flying if s.mode in ("ASCENDING", "HOVERING"))
        after = [s for s in flying if s.stamp_ns >= stop.stamp_ns]
        past = [math.dist(s.position[:2], stop.position[:2]) for s in after]
        last_out = max(
            (s.stamp_ns for s, d in zip(after, past, strict=True) if d > POSITION_TOL_M),
            default=stop.stamp_ns,
        )
        z_goal = flying[-1].position[2]
        last_off = max(
            (s.stamp_ns for s in after if abs(s.position[2] - z_goal) > ALTITUDE_TOL_M),
            default=stop.stamp_ns,
        )
        near_s = (goal_ns - flying[near].stamp_ns) / 1e9
        return cls(start_ns, goal_ns, centre, flying, stop, past, near_s, last_out, last_off)


class ModeWatch:
    """Every DroneState mode and autopilot heartbeat mode of drone d1 of ``mission`` as
    they arrive, with their stamps."""

    def __init__(self, session: zenoh.Session, mission: str) -> None:
        self.session = session
        self.mission = mission
        self.states: list[tuple[int, str]] = []
        self.beats: list[tuple[int, str]] = []
        self.held: list[tuple[int, float, float]] = []
        """(stamp, x, y) of every HOLDING state."""
        self.lock = threading.Lock()

    def _on_state(self, sample: zenoh.Sample) -> None:
        s = decode(DroneState, sample.payload.to_bytes())
        with self.lock:
            self.states.append((s.stamp_ns, s.mode))
            if s.mode == "HOLDING":
                self.held.append((s.stamp_ns, s.position[0], s.position[1]))

    def _on_beat(self, sample: zenoh.Sample) -> None:
        b = decode(AutopilotHeartbeat, sample.payload.to_bytes())
        with self.lock:
            self.beats.append((b.stamp_ns, b.mode))

    def __enter__(self) -> ModeWatch:
        self.subs = [
            self.session.declare_subscriber(keys.drone_state(self.mission, "d1"), self._on_state),
            self.session.declare_subscriber(
                keys.drone_autopilot(self.mission, "d1", "heartbeat"), self._on_beat
            ),
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        for sub in self.subs:
            sub.undeclare()


def drone_log(out: Path) -> str:
    """The drone's log of the mission run into ``out`` ("" without one)."""
    logs = next(out.glob("*.logs"), None)
    return (logs / "drone.log").read_text() if logs is not None else ""


def loop_summary(log: str) -> str | None:
    """The drone's control loop figures (JSON) in its log, or None."""
    loop = re.search(r'"loop": (\{[^}]*\})', log)
    return loop.group(1) if loop else None


def read_states(out: Path, mission: str) -> list[DroneState]:
    """The DroneStates of drone d1 in every recording in ``out``."""
    return [s for mcap in out.glob("*.mcap") for s in _read(mcap, mission)[0]]


def read_recording(
    out: Path, mission: str
) -> tuple[list[DroneState], list[AutopilotLocalPosition]]:
    """The DroneStates and autopilot LOCAL_POSITION_NEDs of drone d1 in the one
    recording in ``out``."""
    (mcap,) = out.glob("*.mcap")
    return _read(mcap, mission)


def _read(mcap: Path, mission: str) -> tuple[list[DroneState], list[AutopilotLocalPosition]]:
    states: list[DroneState] = []
    positions: list[AutopilotLocalPosition] = []
    with open(mcap, "rb") as stream:
        for _s, channel, message in make_reader(stream).iter_messages():
            if channel.topic == keys.drone_state(mission, "d1"):
                states.append(decode(DroneState, message.data))
            elif channel.topic == keys.drone_autopilot(mission, "d1", "local_position_ned"):
                positions.append(decode(AutopilotLocalPosition, message.data))
    return states, positions


def sitl_seconds(positions: list[AutopilotLocalPosition], from_ns: int, to_ns: int) -> float | None:
    """SITL's own seconds (LOCAL_POSITION_NED's time_boot_ms) between two mission times."""
    inside = [p for p in positions if from_ns <= p.stamp_ns <= to_ns]
    if len(inside) < 2:
        return None
    span_ns = inside[-1].stamp_ns - inside[0].stamp_ns
    if span_ns <= 0:
        return None
    rate = (inside[-1].time_boot_ms - inside[0].time_boot_ms) / 1e3 / (span_ns / 1e9)
    return rate * (to_ns - from_ns) / 1e9
