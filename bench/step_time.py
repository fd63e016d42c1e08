"""Compute time of one control step of ``DroneCore.step`` (``python -m bench step``).

m targets uniform in [0, 10]², the drone flying the ``paper`` strategy in closed loop
from (0, 0) heading 3π/2, noise-free RSSI at every step. Only ``step`` is timed (the
range-filter updates of ``observe`` are timed apart, per sample).
"""

from __future__ import annotations

import math
import statistics
import time

from drone.core import DroneCore
from drone.vehicle import Pose, Unicycle
from shared.radio import RadioModel
from shared.scenario import Scenario, parse_scenario

CASES = ((60, 300), (1000, 100))
"""(targets, control steps timed)."""


def scenario(m: int, strategy: str = "paper") -> Scenario:
    data = {
        "mission": {"name": "bench", "seed": 1},
        "drone": {"strategy": strategy, "max_beacons": max(2000, m)},
        "targets": {"count": m},
    }
    return parse_scenario(data, "bench")


def measure(m: int, steps: int, strategy: str = "paper") -> tuple[list[float], list[float]]:
    """Seconds per ``step`` and per ``observe`` over ``steps`` control steps."""
    sc = scenario(m, strategy)
    core = DroneCore(sc)
    core.command("start")
    d = sc.drone
    car = Unicycle(
        Pose(d.start[0], d.start[1], d.altitude_m, d.heading_rad),
        d.v_max,
        d.u_max,
        d.w_max,
        d.z_min_m,
        d.z_max_m,
    )
    model = RadioModel.from_config(sc.radio)
    targets = [(b.id, b.position) for b in sc.beacons]
    step_s: list[float] = []
    observe_s: list[float] = []
    for i in range(steps):
        t = i * sc.mission.dt_s
        p = car.pose
        samples = [(b, model.rssi_dbm(math.hypot(p.x - x, p.y - y, p.z))) for b, (x, y) in targets]
        start = time.perf_counter()
        for b, rssi in samples:
            core.observe(b, rssi, t)
        observe_s.append((time.perf_counter() - start) / len(samples))
        start = time.perf_counter()
        decision = core.step(t, p)
        step_s.append(time.perf_counter() - start)
        car.apply(decision.command, sc.mission.dt_s)
    return step_s, observe_s


def main() -> None:
    print("DroneCore.step compute time, strategy paper (python -m bench step)")
    print(f"{'m':>6} {'steps':>6} {'step mean ms':>13} {'step median ms':>15} {'observe µs':>11}")
    for m, steps in CASES:
        step_s, observe_s = measure(m, steps)
        print(
            f"{m:>6} {steps:>6} {1e3 * statistics.fmean(step_s):>13.3f}"
            f" {1e3 * statistics.median(step_s):>15.3f} {1e6 * statistics.median(observe_s):>11.1f}"
        )
