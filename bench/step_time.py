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

Targets: ≤ 1 ms mean at m = 60 and ≤ 5 ms at m = 1000, one core; a moving group at
m = 60 ≤ 2 ms mean and ≤ 10 ms at the 99th percentile.

The process's heap is set as the drone process sets its own (:func:`drone.heap.bound_heap`),
so the figures are the drone's; the setting stays for the rest of the process.

A moving group (``MOBILE``: targets drifting +X at speeds drawn from [0, 0.2] m/s,
σ = 2 dB, the Fig. 7 case and a larger one) is timed too, with the mean, median and
99th percentile per step: its maximum-likelihood fits cost more (drone.motion_fit) and
come in bursts (the multi-start scans).
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass

import numpy as np

from drone.core import DroneCore, Mode
from drone.heap import bound_heap
from drone.vehicle import Unicycle
from shared.radio import RadioModel
from shared.scenario import Scenario, parse_scenario

CASES = ((60, 300), (1000, 100))
"""(targets, control steps timed)."""
MOBILE = ((10, 1200), (60, 600))
"""(targets, control steps timed) of a moving group at σ = 2 dB, strategy pursuit."""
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

    def percentile_ms(self, q: float) -> float:
        return 1e3 * float(np.percentile(self.total_s, q))


def scenario(
    m: int, strategy: str = "pursuit", sigma_db: float = 0.0, speed: float = 0.0
) -> Scenario:
    data = {
        "mission": {"name": "bench", "seed": 1},
        "drone": {"strategy": strategy, "max_beacons": max(2000, m)},
        "radio": {"shadowing_sigma_db": sigma_db},
        "targets": {"count": m, "speed_range": [0.0, speed]},
    }
    return parse_scenario(data, "bench")


def measure(
    m: int, steps: int, strategy: str = "pursuit", sigma_db: float = 0.0, speed: float = 0.0
) -> StepTimes:
    """Times of ``steps`` control steps of a closed-loop flight among ``m`` targets."""
    sc = scenario(m, strategy, sigma_db, speed)
    core = DroneCore(sc)
    core.command("start")
    d = sc.drone
    car = Unicycle.for_drone(d)
    model = RadioModel.from_config(sc.radio)
    rng = np.random.default_rng(7) if sigma_db > 0 else None
    targets = [(b.id, b.position, b.velocity) for b in sc.beacons]
    out = StepTimes([], [], [], [])
    for i in range(steps):
        t = i * sc.mission.dt_s
        p = car.pose
        samples = [
            (b, model.rssi_dbm(math.hypot(p.x - x - vx * t, p.y - y - vy * t, p.z), rng))
            for b, (x, y), (vx, vy) in targets
        ]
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
    heap = "the drone's" if bound_heap() else "the C library's default"
    print("Drone core compute per control step: observe() of its samples + step()")
    print(f"(heap: {heap}, drone.heap)")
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
    print("\nA moving group (drifting +X, speeds in [0, 0.2] m/s, σ = 2 dB), pursuit, one run")
    print(f"{'m':>5} {'steps':>5} {'mean ms':>8} {'median ms':>10} {'p99 ms':>7} {'max ms':>7}")
    for m, steps in MOBILE:
        r = measure(m, steps, "pursuit", sigma_db=2.0, speed=0.2)
        print(
            f"{m:>5} {steps:>5} {r.mean_ms():>8.3f} {r.percentile_ms(50):>10.3f}"
            f" {r.percentile_ms(99):>7.2f} {1e3 * max(r.total_s):>7.2f}"
        )
