"""Compute time of one control step of the drone core (``python -m bench step``).

m targets uniform in [0, 10]², the drone flying in closed loop from (0, 0) heading
3π/2, noise-free RSSI from every beacon at every step (10 Hz, one sample per beacon per
step). Timed per control step: the ``observe`` calls of its samples plus
``DroneCore.step`` — the work the drone does each period. Reported for the default
strategy ``pursuit`` and for ``paper``: the mean per step over the whole flight (the
core goes on working after it converged: every reading is still folded in), the mean
over the steps while navigating, the mean of ``step`` alone and of one ``observe``.
Each case runs ``REPEATS`` times and the fastest run is reported (the machine is shared;
the fastest run is the one least disturbed by other processes).

Targets (issue 4): ≤ 100 µs mean at m = 60 and ≤ 2 ms at m = 1000, one core.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass

from drone.core import DroneCore, Mode
from drone.vehicle import Pose, Unicycle
from shared.radio import RadioModel
from shared.scenario import Scenario, parse_scenario

CASES = ((60, 300), (1000, 100))
"""(targets, control steps timed)."""
STRATEGIES = ("pursuit", "paper")
REPEATS = 3


@dataclass(frozen=True)
class StepTimes:
    total_s: list[float]
    """Per control step: its observe calls plus step."""
    step_s: list[float]
    observe_s: list[float]
    """Per control step: the mean time of one observe call."""
    navigating: list[bool]

    def mean_ms(self, which: str = "total", navigating_only: bool = False) -> float:
        values = getattr(self, f"{which}_s")
        if navigating_only:
            values = [v for v, nav in zip(values, self.navigating, strict=True) if nav]
        return 1e3 * statistics.fmean(values) if values else math.nan


def scenario(m: int, strategy: str = "pursuit") -> Scenario:
    data = {
        "mission": {"name": "bench", "seed": 1},
        "drone": {"strategy": strategy, "max_beacons": max(2000, m)},
        "targets": {"count": m},
    }
    return parse_scenario(data, "bench")


def measure(m: int, steps: int, strategy: str = "pursuit") -> StepTimes:
    """Times of ``steps`` control steps of a closed-loop flight among ``m`` targets."""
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
    out = StepTimes([], [], [], [])
    for i in range(steps):
        t = i * sc.mission.dt_s
        p = car.pose
        samples = [(b, model.rssi_dbm(math.hypot(p.x - x, p.y - y, p.z))) for b, (x, y) in targets]
        mode = core.mode
        start = time.perf_counter()
        for b, rssi in samples:
            core.observe(b, rssi, t)
        middle = time.perf_counter()
        decision = core.step(t, p)
        end = time.perf_counter()
        out.total_s.append(end - start)
        out.step_s.append(end - middle)
        out.observe_s.append((middle - start) / len(samples))
        out.navigating.append(mode in (Mode.NAVIGATING, Mode.FOLLOWING))
        car.apply(decision.command, sc.mission.dt_s)
    return out


def best(m: int, steps: int, strategy: str) -> StepTimes:
    runs = [measure(m, steps, strategy) for _ in range(REPEATS)]
    return min(runs, key=lambda r: r.mean_ms())


def main() -> None:
    print("Drone core compute per control step: observe() of its samples + step()")
    print("(python -m bench step; noise-free, one sample per beacon per step, fastest of 3)")
    print(
        f"{'strategy':>8} {'m':>5} {'steps':>5} {'total ms':>9} {'navigating ms':>14}"
        f" {'step ms':>8} {'observe µs':>11}"
    )
    for strategy in STRATEGIES:
        for m, steps in CASES:
            r = best(m, steps, strategy)
            print(
                f"{strategy:>8} {m:>5} {steps:>5} {r.mean_ms():>9.3f}"
                f" {r.mean_ms(navigating_only=True):>14.3f} {r.mean_ms('step'):>8.3f}"
                f" {1e3 * r.mean_ms('observe'):>11.2f}"
            )
