"""Quality of a strategy over many random groups (``python -m bench quality``).

For m = 10, 20, …, 60 targets uniform in [0, 10]² and 50 seeds each, the drone starts
at (0, 0) heading 3π/2 with the paper's Table 2 parameters, noise-free RSSI at 10 Hz,
for at most 120 s. Figures per m: ratio = largest distance from the final position to a
target / Welzl radius (mean, median, p95, max), the share of runs that stop (condition
(7) or (8) fired), the median time to stop, and the median ratio of the runs that
stopped (a stop far from the optimum is a false stop). Runs in parallel on 2 processes.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from groundstation.experiments.runs import StaticTask, static_scenario
from groundstation.simulate import simulate
from shared.scenario import Scenario

SIZES = (10, 20, 30, 40, 50, 60)
SEEDS = 50
DURATION_S = 120.0
WORKERS = 2


@dataclass(frozen=True)
class Outcome:
    m: int
    seed: int
    ratio: float
    stop_time_s: float | None


def scenario(m: int, seed: int, strategy: str = "paper", sigma_db: float = 0.0) -> Scenario:
    """Table 3's setting (the experiments' static runs), for at most :data:`DURATION_S`."""
    return static_scenario(StaticTask(strategy, m, seed, sigma_db, DURATION_S))


def run_one(m: int, seed: int, strategy: str = "paper", sigma_db: float = 0.0) -> Outcome:
    run = simulate(scenario(m, seed, strategy, sigma_db))
    ratio = run.result.ratio
    return Outcome(m, seed, math.nan if ratio is None else ratio, run.stop_time_s)


def run_all(
    strategy: str = "paper",
    sigma_db: float = 0.0,
    sizes: tuple[int, ...] = SIZES,
    seeds: int = SEEDS,
) -> list[Outcome]:
    """Every (m, seed) run, in parallel, with a progress bar on stderr."""
    from tqdm import tqdm

    tasks = [(m, s) for m in sizes for s in range(1, seeds + 1)]
    tasks.sort(key=lambda t: -t[0])  # the longest first: better packing
    out: list[Outcome] = []
    workers = min(WORKERS, os.cpu_count() or 1)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_one, m, s, strategy, sigma_db) for m, s in tasks]
        for future in tqdm(as_completed(futures), total=len(futures), file=sys.stderr):
            out.append(future.result())
    return sorted(out, key=lambda o: (o.m, o.seed))


def table(outcomes: list[Outcome]) -> str:
    head = (
        f"{'m':>4} {'runs':>5} {'mean':>7} {'median':>7} {'p95':>7} {'max':>7}"
        f" {'stopped':>8} {'t_stop med s':>12} {'ratio|stopped med':>18}"
    )
    lines = [head]
    for m in sorted({o.m for o in outcomes}):
        rows = [o for o in outcomes if o.m == m]
        ratios = np.array([o.ratio for o in rows])
        stops = [o for o in rows if o.stop_time_s is not None]
        t_stop = (
            statistics.median(o.stop_time_s for o in stops if o.stop_time_s is not None)
            if stops
            else math.nan
        )
        r_stop = statistics.median(o.ratio for o in stops) if stops else math.nan
        lines.append(
            f"{m:>4} {len(rows):>5} {ratios.mean():>7.3f} {np.median(ratios):>7.3f}"
            f" {np.percentile(ratios, 95):>7.3f} {ratios.max():>7.3f}"
            f" {100.0 * len(stops) / len(rows):>7.0f}% {t_stop:>12.1f} {r_stop:>18.3f}"
        )
    return "\n".join(lines)


def main() -> None:
    print(
        f"strategy paper: targets uniform in [0, 10]², start (0, 0) heading 3π/2, "
        f"Table 2 parameters, noise-free, {DURATION_S:.0f} s max, {SEEDS} seeds per m "
        "(python -m bench quality)"
    )
    print(table(run_all("paper")))
