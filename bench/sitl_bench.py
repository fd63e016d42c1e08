"""The MAVLink vehicle on ArduCopter SITL (``python -m bench sitl``; RANGECOVER_SITL).

1. fig5 as ``run --vehicle sitl`` (speed-up = time scale 10, then 5): the ratio at the
   end, the time from take-off (first LOCAL_POSITION_NED 0.1 m up) and from ``start`` to
   the goal against the unicycle's time to its goal in ``simulate`` (the same event on
   both: the drone reports ``goal_reached``, i.e. the strategy stopped it over the centre,
   it is at the covering altitude and, the real vehicle, back within its position
   tolerance of that stop), the setpoint stream's rate and gaps (the drone's log: each
   gap over 200 ms with the sender's wait for a CPU meanwhile), the approach: the time
   spent within 0.5 m of the optimum before the goal, from the strategy's stop to the
   goal, the overshoot past the stop.
2. Two flights with the test harness: a 3 s link cut (a TCP proxy dropping both ways) →
   HOLDING, and link-up → NAVIGATING (the drone's DroneState stamps), then ``abort`` while
   navigating; and ``hold`` for ``HOLD_S`` (the position hold error: the EKF's distance
   from the held point, the pose the drone stopped on, from ``SETTLE_S`` on), ``resume``,
   ``land`` while navigating, then ``abort`` while landing. Each → the
   autopilot's mode (its heartbeat, 10 Hz of its time, as the drone republishes it; and
   the COMMAND_ACK in the drone's log). Times are mission seconds.
"""

from __future__ import annotations

import json
import math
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

from groundstation.simulate import simulate
from groundstation.sitl import HOW_TO_BUILD, sitl_paths
from shared import keys
from shared.messages import AutopilotHeartbeat, AutopilotLocalPosition, DroneState, decode
from shared.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "fig5_sitl.toml"
UNICYCLE = ROOT / "scenarios" / "fig5.toml"
MISSION = "fig5sitl"
MISSION_SCALES = (10.0, 5.0)
LATENCY_SCALE = 5.0
HOLD_S = 12.0
SETTLE_S = 2.0
"""The command and link flights run at speed-up 5: at 10, a 10 ms stall of a process on
a loaded 2-core machine is already 0.1 s of mission time."""


def _mission(out: Path, scale: float) -> None:
    print(f"(fig5 at speed-up {scale:g})")
    done = subprocess.run(
        [
            *(sys.executable, "-m", "groundstation", "run", str(SCENARIO), "--vehicle", "sitl"),
            *("--time-scale", f"{scale:g}", "--out", str(out), "--json", "--no-report"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    if done.returncode != 0:
        print(f"mission failed ({done.returncode}):\n{done.stderr[-2000:]}")
        return
    result = json.loads(done.stdout)
    (mcap,) = out.glob("*.mcap")
    states: list[DroneState] = []
    lifted_ns: int | None = None
    with open(mcap, "rb") as stream:
        for _s, channel, message in make_reader(stream).iter_messages():
            if channel.topic == keys.drone_state(MISSION, "d1"):
                states.append(decode(DroneState, message.data))
            elif lifted_ns is None and channel.topic == keys.drone_autopilot(
                MISSION, "d1", "local_position_ned"
            ):
                p = decode(AutopilotLocalPosition, message.data)
                lifted_ns = p.stamp_ns if p.z < -0.1 else None
    start = next(s.stamp_ns for s in states if s.mode != "IDLE")
    goal = next(s.stamp_ns for s in states if s.goal_reached)
    reference = simulate(load_scenario(UNICYCLE)).result
    unicycle = reference.final_time_s if reference.converged else math.nan
    centre = result["optimal_center"]
    flying = [s for s in states if start <= s.stamp_ns <= goal]
    dist = [math.dist(s.position[:2], centre) for s in flying]
    near = next((i for i, d in enumerate(dist) if d <= 0.5), len(dist) - 1)
    near_s = (goal - flying[near].stamp_ns) / 1e9
    stop = next(s for s in flying if s.mode in ("ASCENDING", "HOVERING"))
    past = [
        math.dist(s.position[:2], stop.position[:2]) for s in flying if s.stamp_ns >= stop.stamp_ns
    ]
    settle_s = (goal - stop.stamp_ns) / 1e9
    (logs,) = out.glob("*.logs")
    text = (logs / "drone.log").read_text()
    rate = re.search(r"setpoints: (\d+) at ([\d.]+) Hz, largest gap (\d+) ms.*?(\d+) gaps", text)
    gaps = re.search(r"setpoint gaps > .*", text)
    sender = re.search(r"setpoint sender at (.*)", text)
    takeoff = re.search(r"took off: .*", text)
    print(f"ratio at the end                         {result['ratio']:.4f} (target <= 1.01)")
    print(f"all targets in view                      {result['covered']}")
    if lifted_ns is not None:
        total = (goal - lifted_ns) / 1e9
        print(
            f"take-off -> over the optimum (goal)      {total:.1f} s / unicycle {unicycle:.1f} s"
            f" = {total / unicycle:.2f} (target <= 1.5)"
        )
    nav = (goal - start) / 1e9
    print(f"start -> over the optimum                {nav:.1f} s = {nav / unicycle:.2f}x unicycle")
    print(f"take-off                                 {takeoff.group(0) if takeoff else '-'}")
    if rate is not None:
        n, hz, largest, over = rate.groups()
        print(f"setpoint stream: rate                    {hz} Hz ({n} setpoints; target >= 10)")
        print(f"setpoint stream: largest gap             {largest} ms (mission time)")
        print(f"setpoint stream: gaps > 200 ms           {over} (target 0)")
    if gaps is not None:
        print(f"  {gaps.group(0)}")
    print(f"setpoint sender                          {sender.group(1) if sender else '-'}")
    print(f"within 0.5 m of the centre until goal    {near_s:.1f} s")
    print(f"stop -> goal (settled at the stop)       {settle_s:.1f} s")
    print(f"largest distance from the stop till goal {max(past):.3f} m (overshoot)")
    print(
        f"EKF from the optimum at the stop / goal  {math.dist(stop.position[:2], centre):.3f} m"
        f" / {dist[-1]:.3f} m"
    )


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


def main() -> None:
    if sitl_paths() is None:
        print(f"skipped: {HOW_TO_BUILD}")
        return
    for scale in MISSION_SCALES:
        with tempfile.TemporaryDirectory() as out:
            _mission(Path(out), scale)
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("a", "b"):
            (Path(tmp) / name).mkdir()
        _latencies(Path(tmp))
