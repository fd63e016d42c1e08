"""The MAVLink vehicle on ArduCopter SITL (``python -m bench sitl``; RANGECOVER_SITL).

1. fig5 as ``run --vehicle sitl`` (speed-up = time scale 10, 5, then 2): the ratio at the
   end, the time from take-off (first LOCAL_POSITION_NED 0.1 m up) and from ``start`` to
   the goal against the unicycle's time to its goal in ``simulate`` (the same event on
   both: the drone reports ``goal_reached``, i.e. the strategy stopped it over the centre,
   it is at the covering altitude and, the real vehicle, back within its position
   tolerance of that stop), the setpoint stream's rate and gaps (the drone's log: each
   gap over 200 ms with the sender's wait for a CPU meanwhile), the approach: the time
   spent within 0.5 m of the optimum before the goal, from the strategy's stop to the
   goal, the overshoot past the stop. Where the time goes: take-off → start, start →
   the strategy's stop, stop → goal (with the last time the vehicle was beyond its
   position tolerance of the stop, and beyond its altitude tolerance of the goal
   altitude), SITL's own clock against the mission clock (LOCAL_POSITION_NED's
   ``time_boot_ms``: below 1, SITL did not keep the speed-up), and the share of the
   control ticks the drone ran (below 1, its loop did not keep the time scale).
   ``--runs N`` flies N missions per speed-up and prints the medians.
2. Two flights with the test harness: a 3 s link cut (a TCP proxy dropping both ways) →
   HOLDING, and link-up → NAVIGATING (the drone's DroneState stamps), then ``abort`` while
   navigating; and ``hold`` for ``HOLD_S`` (the position hold error: the EKF's distance
   from the held point, the pose the drone stopped on, from ``SETTLE_S`` on), ``resume``,
   ``land`` while navigating, then ``abort`` while landing. Each → the
   autopilot's mode (its heartbeat, 10 Hz of its time, as the drone republishes it; and
   the COMMAND_ACK in the drone's log). Times are mission seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from drone.mavlink_vehicle import ALTITUDE_TOL_M, POSITION_TOL_M
from groundstation.simulate import simulate
from groundstation.sitl import HOW_TO_BUILD, sitl_paths
from shared import keys
from shared.messages import AutopilotHeartbeat, AutopilotLocalPosition, DroneState, decode
from shared.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "fig5_sitl.toml"
UNICYCLE = ROOT / "scenarios" / "fig5.toml"
MISSION = "fig5sitl"
MISSION_SCALES = (10.0, 5.0, 2.0)
DT_S = 0.1
"""fig5_sitl.toml's control period (mission s)."""
LATENCY_SCALE = 5.0
HOLD_S = 12.0
SETTLE_S = 2.0
"""The command and link flights run at speed-up 5: at 10, a 10 ms stall of a process on
a loaded 2-core machine is already 0.1 s of mission time."""


class _CpuWatch:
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


def _mission(out: Path, scale: float) -> dict[str, float] | None:
    """One fig5 mission at speed-up ``scale``; its figures, printed and returned."""
    print(f"(fig5 at speed-up {scale:g})")
    argv = [
        *(sys.executable, "-m", "groundstation", "run", str(SCENARIO), "--vehicle", "sitl"),
        *("--time-scale", f"{scale:g}", "--out", str(out), "--json", "--no-report"),
    ]
    with subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    ) as launcher:
        watch = _CpuWatch(launcher.pid)
        try:
            stdout, stderr = launcher.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            launcher.kill()
            stdout, stderr = launcher.communicate()
        finally:
            watch.close()
    done = subprocess.CompletedProcess(argv, launcher.returncode, stdout, stderr)
    logs = next(out.glob("*.logs"), None)
    text = (logs / "drone.log").read_text() if logs is not None else ""
    loop = re.search(r'"loop": (\{[^}]*\})', text)
    if done.returncode != 0:
        print(f"mission failed ({done.returncode}):\n{done.stderr[-2000:]}")
        print(f"  the drone's control loop: {loop.group(1) if loop else '-'}")
        streamed = re.search(r"setpoints: .*", text)
        print(f"  {streamed.group(0) if streamed else 'no setpoint stream summary'}")
        listed = re.search(r"setpoint gaps > .*", text)
        if listed is not None:
            print(f"  {listed.group(0)}")
        _cpu_failed(watch, loop.group(1) if loop else None)
        states_of_failed = _states(out)
        moving = [s for s in states_of_failed if s.mode != "IDLE"]
        if len(moving) > 1:
            print(f"  from start to the last state ({moving[-1].mode}):")
            _cpu(watch, scale, moving[0].stamp_ns, moving[-1].stamp_ns, len(moving))
        return None
    result = json.loads(done.stdout)
    (mcap,) = out.glob("*.mcap")
    states: list[DroneState] = []
    positions: list[AutopilotLocalPosition] = []
    with open(mcap, "rb") as stream:
        for _s, channel, message in make_reader(stream).iter_messages():
            if channel.topic == keys.drone_state(MISSION, "d1"):
                states.append(decode(DroneState, message.data))
            elif channel.topic == keys.drone_autopilot(MISSION, "d1", "local_position_ned"):
                positions.append(decode(AutopilotLocalPosition, message.data))
    lifted_ns = next((p.stamp_ns for p in positions if p.z < -0.1), None)
    start = next((s.stamp_ns for s in states if s.mode != "IDLE"), None)
    goal = next((s.stamp_ns for s in states if s.goal_reached), None)
    if start is None or goal is None:
        print(
            f"no goal reached (converged {result['converged']}, ratio {result['ratio']:.4f},"
            f" ended at {result['final_time_s']} s)"
        )
        print(f"  the drone's control loop: {loop.group(1) if loop else '-'}")
        moving = [s for s in states if s.mode != "IDLE"]
        if len(moving) > 1:
            _cpu(watch, scale, moving[0].stamp_ns, moving[-1].stamp_ns, len(moving))
        return None
    reference = simulate(load_scenario(UNICYCLE)).result
    unicycle = reference.final_time_s if reference.converged else math.nan
    centre = result["optimal_center"]
    flying = [s for s in states if start <= s.stamp_ns <= goal]
    dist = [math.dist(s.position[:2], centre) for s in flying]
    near = next((i for i, d in enumerate(dist) if d <= 0.5), len(dist) - 1)
    near_s = (goal - flying[near].stamp_ns) / 1e9
    stop = next(s for s in flying if s.mode in ("ASCENDING", "HOVERING"))
    after = [s for s in flying if s.stamp_ns >= stop.stamp_ns]
    past = [math.dist(s.position[:2], stop.position[:2]) for s in after]
    settle_s = (goal - stop.stamp_ns) / 1e9
    last_out = max(
        (s.stamp_ns for s, d in zip(after, past, strict=True) if d > POSITION_TOL_M),
        default=stop.stamp_ns,
    )
    z_goal = flying[-1].position[2]
    last_off = max(
        (s.stamp_ns for s in after if abs(s.position[2] - z_goal) > ALTITUDE_TOL_M),
        default=stop.stamp_ns,
    )
    rate = re.search(r"setpoints: (\d+) at ([\d.]+) Hz, largest gap (\d+) ms.*?(\d+) gaps", text)
    gaps = re.search(r"setpoint gaps > .*", text)
    sender = re.search(r"setpoint sender at (.*)", text)
    takeoff = re.search(r"took off: .*", text)
    figures: dict[str, float] = {"ratio": result["ratio"]}
    print(f"ratio at the end                         {result['ratio']:.4f} (target <= 1.01)")
    print(f"all targets in view                      {result['covered']}")
    if lifted_ns is not None:
        total = (goal - lifted_ns) / 1e9
        figures["takeoff_to_goal"] = total / unicycle
        print(
            f"take-off -> over the optimum (goal)      {total:.1f} s / unicycle {unicycle:.1f} s"
            f" = {total / unicycle:.2f} (target <= 1.5)"
        )
        sitl_s = _sitl_seconds(positions, lifted_ns, goal)
        if sitl_s is not None:
            figures["sitl_clock"] = sitl_s / total
            print(
                f"  the same on SITL's clock               {sitl_s:.1f} s = {sitl_s / unicycle:.2f}"
                f" (SITL ran at {sitl_s / total:.2f} of the mission clock)"
            )
        print(f"  take-off (0.1 m up) -> start           {(start - lifted_ns) / 1e9:.1f} s")
    nav = (goal - start) / 1e9
    print(f"start -> over the optimum                {nav:.1f} s = {nav / unicycle:.2f}x unicycle")
    print(
        f"  start -> the strategy's stop           {(stop.stamp_ns - start) / 1e9:.1f} s"
        f" (unicycle {reference.time_to_converge_s or math.nan:.1f} s)"
    )
    print(
        f"  stop -> goal                           {settle_s:.1f} s: last beyond"
        f" {POSITION_TOL_M:g} m of the stop {(last_out - stop.stamp_ns) / 1e9:.1f} s,"
        f" last beyond {ALTITUDE_TOL_M:g} m of the goal altitude"
        f" {(last_off - stop.stamp_ns) / 1e9:.1f} s after the stop"
    )
    ticks_due = (goal - start) / 1e9 / DT_S
    figures["ticks_run"] = len(flying) / ticks_due
    print(
        f"  control ticks run, start -> goal       {len(flying)} of {ticks_due:.0f} due"
        f" ({len(flying) / ticks_due:.0%}); the loop: {loop.group(1) if loop else '-'}"
    )
    _cpu(watch, scale, start, goal, len(flying))
    print(f"take-off                                 {takeoff.group(0) if takeoff else '-'}")
    if rate is not None:
        n, hz, largest, over = rate.groups()
        figures["gaps"] = float(over)
        print(f"setpoint stream: rate                    {hz} Hz ({n} setpoints; target >= 10)")
        print(f"setpoint stream: largest gap             {largest} ms (mission time)")
        print(f"setpoint stream: gaps > 200 ms           {over} (target 0)")
    if gaps is not None:
        print(f"  {gaps.group(0)}")
    print(f"setpoint sender                          {sender.group(1) if sender else '-'}")
    print(f"within 0.5 m of the centre until goal    {near_s:.1f} s")
    print(f"largest distance from the stop till goal {max(past):.3f} m (overshoot)")
    print(
        f"EKF from the optimum at the stop / goal  {math.dist(stop.position[:2], centre):.3f} m"
        f" / {dist[-1]:.3f} m"
    )
    return figures


def _cpu(watch: _CpuWatch, scale: float, start_ns: int, goal_ns: int, ticks: int) -> None:
    """CPU used from start to goal: the drone's loop per tick, and in cores."""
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
        need = per_tick_ms / 1e3 * scale / DT_S
        print(
            f"  the drone's loop: {per_tick_ms:.1f} ms CPU per tick run: all ticks at speed-up"
            f" {scale:g} need {need:.2f} of a core for it alone"
        )
    if parts:
        print(f"  CPU (cores) start -> goal: {', '.join(parts)}")


def _states(out: Path) -> list[DroneState]:
    states: list[DroneState] = []
    for mcap in out.glob("*.mcap"):
        with open(mcap, "rb") as stream:
            for _s, channel, message in make_reader(stream).iter_messages():
                if channel.topic == keys.drone_state(MISSION, "d1"):
                    states.append(decode(DroneState, message.data))
    return states


def _cpu_failed(watch: _CpuWatch, loop: str | None) -> None:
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


def _sitl_seconds(
    positions: list[AutopilotLocalPosition], from_ns: int, to_ns: int
) -> float | None:
    """SITL's own seconds (LOCAL_POSITION_NED's time_boot_ms) between two mission times."""
    inside = [p for p in positions if from_ns <= p.stamp_ns <= to_ns]
    if len(inside) < 2:
        return None
    span_ns = inside[-1].stamp_ns - inside[0].stamp_ns
    if span_ns <= 0:
        return None
    rate = (inside[-1].time_boot_ms - inside[0].time_boot_ms) / 1e3 / (span_ns / 1e9)
    return rate * (to_ns - from_ns) / 1e9


def _first(stamps: list[tuple[int, str]], after_ns: int, mode: str) -> float | None:
    for stamp, seen in stamps:
        if stamp >= after_ns and seen == mode:
            return (stamp - after_ns) / 1e9
    return None


class _Seen:
    """Every DroneState mode and autopilot heartbeat mode, with their stamps."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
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

    def __enter__(self) -> _Seen:
        self.subs = [
            self.session.declare_subscriber(keys.drone_state(MISSION, "d1"), self._on_state),
            self.session.declare_subscriber(
                keys.drone_autopilot(MISSION, "d1", "heartbeat"), self._on_beat
            ),
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        for sub in self.subs:
            sub.undeclare()


def _flight(tmp: Path, cut_link: bool, commands: tuple[str, ...]) -> dict[str, float | None]:
    """One flight: ``start``, (a 3 s link cut,) then ``commands`` in turn, each once the
    autopilot is in the mode the one before asked for. Mission seconds to each change."""
    paths = sitl_paths()
    assert paths is not None
    from tests.sitl_harness import flight

    modes = {"land": "LAND", "abort": "RTL"}
    out: dict[str, float | None] = {}
    cut = up = 0
    with flight(tmp, paths, LATENCY_SCALE) as f, _Seen(f.session) as seen:
        asked: list[tuple[str, str, int]] = []
        clock = f.harness.clock
        f.wait_autopilot_mode("GUIDED")
        f.command("start")
        f.harness.wait_state("moving", lambda s: s.speed_mps > 0.3)
        if cut_link:
            cut = clock.now_ns()
            f.proxy.cut_event.set()
            time.sleep(3.0 / LATENCY_SCALE)
            up = clock.now_ns()
            f.proxy.cut_event.clear()
            f.harness.wait_state("resumed", lambda s: s.mode == "NAVIGATING")
            time.sleep(1.0 / LATENCY_SCALE)
        else:
            _hold(f, seen)
        previous = "GUIDED"
        for name in commands:
            asked.append((name, previous, clock.now_ns()))
            f.command(name)
            previous = modes[name]
            f.wait_autopilot_mode(previous)
        time.sleep(0.2)
        with seen.lock:
            if cut_link:
                out["held"] = _first(seen.states, cut, "HOLDING")
                out["resumed"] = _first(seen.states, up, "NAVIGATING")
            for name, before, at in asked:
                out[f"{name} from {before}"] = _first(seen.beats, at, modes[name])
    acks = re.findall(r"mode (\w+): acknowledged (\d+) ms", f.harness.log("drone"))
    print(f"set-mode acknowledged after (ms)         {acks}")
    return out


def _hold(f: Any, seen: _Seen) -> None:
    """``hold`` for ``HOLD_S``, then ``resume``; print the position hold error."""
    f.command("hold")
    f.harness.wait_state("held", lambda s: s.mode == "HOLDING")
    time.sleep(HOLD_S / LATENCY_SCALE)
    f.command("resume")
    f.harness.wait_state("moving again", lambda s: s.mode == "NAVIGATING" and s.speed_mps > 0.3)
    with seen.lock:
        held = list(seen.held)
    t0, x0, y0 = held[0]
    error = sorted(math.dist((x, y), (x0, y0)) for t, x, y in held if t >= t0 + SETTLE_S * 1e9)
    if error:
        p50, p95 = error[len(error) // 2], error[min(len(error) - 1, int(0.95 * len(error)))]
        print(
            f"position hold: EKF from the held point   p50 {p50:.3f} m, p95 {p95:.3f} m,"
            f" max {error[-1]:.3f} m ({len(error)} states, {SETTLE_S:g}-{HOLD_S:g} s after hold)"
        )


def _latencies(tmp: Path) -> None:
    print(f"(command and link flights at speed-up {LATENCY_SCALE:g})")
    figures = _flight(tmp / "a", True, ("abort",))
    figures |= _flight(tmp / "b", False, ("land", "abort"))

    def fmt(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f} s"

    for key in ("land from GUIDED", "abort from GUIDED", "abort from LAND"):
        mode = "LAND" if key.startswith("land") else "RTL"
        print(f"{key:<17} -> autopilot {mode:<4} (heartbeat) {fmt(figures.get(key))} (<= 0.5 s)")
    held = figures.get("held")
    print(f"link cut -> HOLDING                      {fmt(held)} (1 s to call it lost)")
    if held is not None:
        print(f"  beyond the 1 s detection               {held - 1.0:.2f} s (target <= 0.5 s)")
    print(f"link up  -> NAVIGATING                   {fmt(figures.get('resumed'))} (target <= 1 s)")


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    n = len(ordered)
    return ordered[n // 2] if n % 2 else (ordered[n // 2 - 1] + ordered[n // 2]) / 2


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench sitl")
    parser.add_argument(
        "--runs", type=int, default=1, help="missions per speed-up (default 1; 0: none)"
    )
    parser.add_argument(
        "--scales",
        default=",".join(f"{s:g}" for s in MISSION_SCALES),
        help="speed-ups of the missions, comma-separated (default 10,5,2)",
    )
    parser.add_argument("--missions-only", action="store_true", help="no command and link flights")
    args = parser.parse_args(argv or [])
    if sitl_paths() is None:
        print(f"skipped: {HOW_TO_BUILD}")
        return
    try:
        scales = [float(s) for s in args.scales.split(",")]
    except ValueError:
        parser.error(f"--scales {args.scales!r}: not a comma-separated list of numbers")
    if args.runs < 0 or not all(math.isfinite(s) and s > 0 for s in scales):
        parser.error("--runs must be >= 0 and each speed-up > 0")
    for scale in scales:
        runs: list[dict[str, float]] = []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory() as out:
                figures = _mission(Path(out), scale)
            if figures is not None:
                runs.append(figures)
        if args.runs > 1:  # the medians
            print(f"(speed-up {scale:g}: {len(runs)} of {args.runs} missions ended)")
            for key in ("takeoff_to_goal", "ratio", "gaps", "sitl_clock", "ticks_run"):
                values = [r[key] for r in runs if key in r]
                if values:
                    print(
                        f"  {key:<16} median {_median(values):.3f}"
                        f" (min {min(values):.3f}, max {max(values):.3f})"
                    )
    if args.missions_only:
        return
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("a", "b"):
            (Path(tmp) / name).mkdir()
        _latencies(Path(tmp))
