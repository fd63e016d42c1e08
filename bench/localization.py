"""Least squares vs EKF-refined localisation on a known path (``python -m bench localization``).

The path is the drone's own from the noise-free ``paper`` run of ``scenarios/fig5.toml``
(seed 1: a turn, then long curved legs and an orbit). Along it, RSSI of the 10 targets
is drawn with shadowing σ = 0, 1, 2, 4 dB (10 seeds each), filtered by the range bank,
and fed both to the plain least-squares localizer and to the EKF-refined one. Printed:
the median and p95 position error over targets and seeds at 20, 60 and 120 s, and the
compute time per step of each.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from drone.localization import Localizer, LocalizerConfig
from drone.ranging import RangeBank, RangeFilterConfig
from drone.vehicle import Pose
from groundstation.simulate import simulate
from shared.radio import RadioModel
from shared.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "fig5.toml"
SIGMAS = (0.0, 1.0, 2.0, 4.0)
SEEDS = 10
CHECKPOINTS_S = (20.0, 60.0, 120.0)


def errors(
    poses: np.ndarray, times: np.ndarray, targets: np.ndarray, sigma: float, seed: int
) -> tuple[dict[str, dict[float, list[float]]], dict[str, float]]:
    """Position errors at the checkpoints and seconds per step, per method."""
    model = RadioModel(-40.0, 2.0, sigma)
    rng = np.random.default_rng([seed, 99])
    bank = RangeBank(model, RangeFilterConfig(), 100)
    methods = {"ls": Localizer(), "ekf": Localizer(LocalizerConfig(refine=True))}
    out: dict[str, dict[float, list[float]]] = {k: {c: [] for c in CHECKPOINTS_S} for k in methods}
    spent = dict.fromkeys(methods, 0.0)
    ids = [f"t{i}" for i in range(len(targets))]
    for (x, y, z, _), t in zip(poses, times, strict=True):
        for ident, (sx, sy) in zip(ids, targets, strict=True):
            bank.observe(ident, model.rssi_dbm(math.hypot(x - sx, y - sy, z), rng), t, z)
        ranges = bank.ranges(t)
        for name, loc in methods.items():
            start = time.perf_counter()
            loc.add(Pose(x, y, z, 0.0), ranges)
            spent[name] += time.perf_counter() - start
        for c in CHECKPOINTS_S:
            if abs(t - c) < 1e-6:
                for name, loc in methods.items():
                    for ident, s in zip(ids, targets, strict=True):
                        est = loc.estimate(ident)
                        out[name][c].append(math.inf if est is None else math.dist(est, s))
    return out, {k: v / len(times) for k, v in spent.items()}


def main() -> None:
    run = simulate(load_scenario(SCENARIO))
    poses, times, targets = run.poses, run.times, run.targets[0]
    print(
        f"localisation error (m) on the paper path of fig5 seed 1, {len(targets)} targets, "
        f"{SEEDS} noise seeds (python -m bench localization)"
    )
    cols = " ".join(f"{f'med@{c:.0f}s':>9} {f'p95@{c:.0f}s':>9}" for c in CHECKPOINTS_S)
    print(f"{'σ dB':>5} {'method':>6} {cols} {'µs/step':>8}")
    for sigma in SIGMAS:
        pooled: dict[str, dict[float, list[float]]] = {}
        per_step: dict[str, list[float]] = {}
        for seed in range(1, SEEDS + 1):
            errs, spent = errors(poses, times, targets, sigma, seed)
            for name, by_time in errs.items():
                for c, values in by_time.items():
                    pooled.setdefault(name, {}).setdefault(c, []).extend(values)
                per_step.setdefault(name, []).append(spent[name])
        for name, by_time in pooled.items():
            cells = " ".join(
                f"{np.median(v):>9.3f} {np.percentile(v, 95):>9.3f}"
                for v in (by_time[c] for c in CHECKPOINTS_S)
            )
            print(f"{sigma:>5.1f} {name:>6} {cells} {1e6 * float(np.mean(per_step[name])):>8.1f}")
