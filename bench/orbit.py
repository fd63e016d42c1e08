"""Why ``paper`` orbits: heading and centre offset once settled (``python -m bench orbit``).

m = 10 targets uniform in [0, 10]², seeds 1–10, the quality benchmark's setting. Over
t ≥ 60 s: the angle between the drone's heading and its line of sight to the farthest
target (the sliding mode of eq. 6 holds ḋ1 = −γδ, i.e. cos α = γδ / v̄), the drone's
distance from the optimal (Welzl) centre, and the rate of the largest range d1.
"""

from __future__ import annotations

import math

import numpy as np

from bench.quality import scenario
from groundstation.simulate import simulate
from shared.geometry import smallest_enclosing_circle

SEEDS = range(1, 11)
SETTLED_S = 60.0


def main() -> None:
    offsets: list[float] = []
    distances: list[float] = []
    rates: list[float] = []
    for seed in SEEDS:
        run = simulate(scenario(10, seed))
        ids = list(run.beacon_ids)
        best = smallest_enclosing_circle(run.targets[0])
        for i in np.flatnonzero(run.times >= SETTLED_S):
            x, y, _, heading = run.poses[i]
            far = run.farthest[i]
            if far is None:
                continue
            sx, sy = run.targets[i][ids.index(far)]
            los = math.atan2(sy - y, sx - x)
            offsets.append(abs((heading - los + math.pi) % (2 * math.pi) - math.pi))
            distances.append(math.hypot(x - best.x, y - best.y))
        settled = run.times >= SETTLED_S
        rates.extend(np.diff(run.max_range[settled]) / np.diff(run.times[settled]))
    predicted = math.degrees(math.acos(0.1 / 0.5))
    print(f"paper strategy, m = 10, seeds 1–10, t ≥ {SETTLED_S:.0f} s (python -m bench orbit)")
    print(
        f"heading off the line of sight to the farthest target: median "
        f"{math.degrees(float(np.median(offsets))):.1f}°, mean "
        f"{math.degrees(float(np.mean(offsets))):.1f}° (sliding mode predicts {predicted:.1f}°)"
    )
    print(
        f"distance from the optimal centre: median {np.median(distances):.2f} m,"
        f" mean {np.mean(distances):.2f} m"
    )
    print(f"rate of the largest range d1: median {np.median(rates):+.3f} m/s")
