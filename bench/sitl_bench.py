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
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.sitl_watch import (
    Approach,
    CpuWatch,
    ModeWatch,
    drone_log,
    loop_summary,
    print_cpu,
    print_cpu_failed,
    read_recording,
    read_states,
    sitl_seconds,
)
from drone.mavlink_vehicle import ALTITUDE_TOL_M, POSITION_TOL_M
from groundstation.simulate import simulate
from groundstation.sitl import HOW_TO_BUILD, sitl_paths
from shared.messages import AutopilotLocalPosition, DroneState
from shared.result import MissionResult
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


@dataclass
class _Run:
    """One mission's run: its speed-up, its processes' CPU, the drone's log and the
    control loop figures (JSON) in it."""

    scale: float
    watch: CpuWatch
    log: str
    loop: str | None

    def cpu(self, start_ns: int, goal_ns: int, ticks: int) -> None:
        print_cpu(self.watch, self.scale, start_ns, goal_ns, ticks, dt_s=DT_S)


def _mission(out: Path, scale: float) -> dict[str, float] | None:
    """One fig5 mission at speed-up ``scale``; its figures, printed and returned."""
    print(f"(fig5 at speed-up {scale:g})")
    done, watch = _launch(out, scale)
    log = drone_log(out)
    run = _Run(scale, watch, log, loop_summary(log))
    if done.returncode != 0:
        _print_failed(run, done, out)
        return None
    result = json.loads(done.stdout)
    states, positions = read_recording(out, MISSION)
    start = next((s.stamp_ns for s in states if s.mode != "IDLE"), None)
    goal = next((s.stamp_ns for s in states if s.goal_reached), None)
    if start is None or goal is None:
        _print_no_goal(run, result, states)
        return None
    reference = simulate(load_scenario(UNICYCLE)).result
    approach = Approach.of(states, start, goal, result["optimal_center"])
    return _Ended(run, result, positions, reference, approach).report()


def _launch(out: Path, scale: float) -> tuple[subprocess.CompletedProcess[str], CpuWatch]:
    """``run --vehicle sitl`` at speed-up ``scale`` into ``out``, its processes watched."""
    argv = [
        *(sys.executable, "-m", "groundstation", "run", str(SCENARIO), "--vehicle", "sitl"),
        *("--time-scale", f"{scale:g}", "--out", str(out), "--json", "--no-report"),
    ]
    with subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    ) as launcher:
        watch = CpuWatch(launcher.pid)
        try:
            stdout, stderr = launcher.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            launcher.kill()
            stdout, stderr = launcher.communicate()
        finally:
            watch.close()
    return subprocess.CompletedProcess(argv, launcher.returncode, stdout, stderr), watch


def _print_failed(run: _Run, done: subprocess.CompletedProcess[str], out: Path) -> None:
    """A mission whose launcher failed: its error, the drone's loop and setpoint stream,
    the CPU its processes used."""
    print(f"mission failed ({done.returncode}):\n{done.stderr[-2000:]}")
    print(f"  the drone's control loop: {run.loop or '-'}")
    streamed = re.search(r"setpoints: .*", run.log)
    print(f"  {streamed.group(0) if streamed else 'no setpoint stream summary'}")
    listed = re.search(r"setpoint gaps > .*", run.log)
    if listed is not None:
        print(f"  {listed.group(0)}")
    print_cpu_failed(run.watch, run.loop)
    moving = [s for s in read_states(out, MISSION) if s.mode != "IDLE"]
    if len(moving) > 1:
        print(f"  from start to the last state ({moving[-1].mode}):")
        run.cpu(moving[0].stamp_ns, moving[-1].stamp_ns, len(moving))


def _print_no_goal(run: _Run, result: dict[str, Any], states: list[DroneState]) -> None:
    """A mission that ended without the drone reporting its goal reached."""
    print(
        f"no goal reached (converged {result['converged']}, ratio {result['ratio']:.4f},"
        f" ended at {result['final_time_s']} s)"
    )
    print(f"  the drone's control loop: {run.loop or '-'}")
    moving = [s for s in states if s.mode != "IDLE"]
    if len(moving) > 1:
        run.cpu(moving[0].stamp_ns, moving[-1].stamp_ns, len(moving))


@dataclass
class _Ended:
    """A mission that reached its goal, against the unicycle's (``reference``)."""

    run: _Run
    result: dict[str, Any]
    positions: list[AutopilotLocalPosition]
    reference: MissionResult
    a: Approach

    @property
    def unicycle(self) -> float:
        """The unicycle's time to its goal (NaN if it did not converge)."""
        return self.reference.final_time_s if self.reference.converged else math.nan

    def report(self) -> dict[str, float]:
        """Print the mission's figures; return those ``--runs`` takes the medians of."""
        ratio = self.result["ratio"]
        figures: dict[str, float] = {"ratio": ratio}
        print(f"ratio at the end                         {ratio:.4f} (target <= 1.01)")
        print(f"all targets in view                      {self.result['covered']}")
        figures |= self._takeoff()
        figures |= self._navigation()
        figures |= self._setpoints()
        self._closing()
        return figures

    def _takeoff(self) -> dict[str, float]:
        """Take-off (0.1 m up) to the goal, on the mission's clock and on SITL's."""
        lifted_ns = next((p.stamp_ns for p in self.positions if p.z < -0.1), None)
        if lifted_ns is None:
            return {}
        goal, unicycle = self.a.goal_ns, self.unicycle
        total = (goal - lifted_ns) / 1e9
        figures = {"takeoff_to_goal": total / unicycle}
        print(
            f"take-off -> over the optimum (goal)      {total:.1f} s / unicycle {unicycle:.1f} s"
            f" = {total / unicycle:.2f} (target <= 1.5)"
        )
        sitl_s = sitl_seconds(self.positions, lifted_ns, goal)
        if sitl_s is not None:
            figures["sitl_clock"] = sitl_s / total
            print(
                f"  the same on SITL's clock               {sitl_s:.1f} s = {sitl_s / unicycle:.2f}"
                f" (SITL ran at {sitl_s / total:.2f} of the mission clock)"
            )
        up_s = (self.a.start_ns - lifted_ns) / 1e9
        print(f"  take-off (0.1 m up) -> start           {up_s:.1f} s")
        return figures

    def _navigation(self) -> dict[str, float]:
        """Start to the goal: to the strategy's stop, then settling; the ticks run, the CPU."""
        a, stop_ns, unicycle = self.a, self.a.stop.stamp_ns, self.unicycle
        nav = (a.goal_ns - a.start_ns) / 1e9
        print(
            f"start -> over the optimum                {nav:.1f} s = {nav / unicycle:.2f}x unicycle"
        )
        print(
            f"  start -> the strategy's stop           {(stop_ns - a.start_ns) / 1e9:.1f} s"
            f" (unicycle {self.reference.time_to_converge_s or math.nan:.1f} s)"
        )
        settle_s = (a.goal_ns - stop_ns) / 1e9
        print(
            f"  stop -> goal                           {settle_s:.1f} s: last beyond"
            f" {POSITION_TOL_M:g} m of the stop {(a.last_out_ns - stop_ns) / 1e9:.1f} s,"
            f" last beyond {ALTITUDE_TOL_M:g} m of the goal altitude"
            f" {(a.last_off_ns - stop_ns) / 1e9:.1f} s after the stop"
        )
        ticks_due = (a.goal_ns - a.start_ns) / 1e9 / DT_S
        print(
            f"  control ticks run, start -> goal       {len(a.flying)} of {ticks_due:.0f} due"
            f" ({len(a.flying) / ticks_due:.0%}); the loop: {self.run.loop or '-'}"
        )
        self.run.cpu(a.start_ns, a.goal_ns, len(a.flying))
        return {"ticks_run": len(a.flying) / ticks_due}

    def _setpoints(self) -> dict[str, float]:
        """The take-off and the setpoint stream, as the drone's log tells them."""
        log = self.run.log
        rate = re.search(r"setpoints: (\d+) at ([\d.]+) Hz, largest gap (\d+) ms.*?(\d+) gaps", log)
        gaps = re.search(r"setpoint gaps > .*", log)
        sender = re.search(r"setpoint sender at (.*)", log)
        takeoff = re.search(r"took off: .*", log)
        figures: dict[str, float] = {}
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
        return figures

    def _closing(self) -> None:
        """How the vehicle closed on the optimum and stayed over the stop."""
        a = self.a
        at_stop = math.dist(a.stop.position[:2], a.centre)
        at_goal = math.dist(a.flying[-1].position[:2], a.centre)
        print(f"within 0.5 m of the centre until goal    {a.near_s:.1f} s")
        print(f"largest distance from the stop till goal {max(a.past):.3f} m (overshoot)")
        print(f"EKF from the optimum at the stop / goal  {at_stop:.3f} m / {at_goal:.3f} m")


def _first(stamps: list[tuple[int, str]], after_ns: int, mode: str) -> float | None:
    for stamp, seen in stamps:
        if stamp >= after_ns and seen == mode:
            return (stamp - after_ns) / 1e9
    return None


def _flight(tmp: Path, cut_link: bool, commands: tuple[str, ...]) -> dict[str, float | None]:
    """One flight: ``start``, (a 3 s link cut,) then ``commands`` in turn, each once the
    autopilot is in the mode the one before asked for. Mission seconds to each change."""
    paths = sitl_paths()
    assert paths is not None
    from tests.sitl_harness import flight

    modes = {"land": "LAND", "abort": "RTL"}
    out: dict[str, float | None] = {}
    cut = up = 0
    with flight(tmp, paths, LATENCY_SCALE) as f, ModeWatch(f.session, MISSION) as seen:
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


def _hold(f: Any, seen: ModeWatch) -> None:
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
