"""What the readings allow on the paper's channel: ``python -m bench coverage_limit``.

The Cramér–Rao bound of the smallest circle's centre for a drone that keeps every target
in view, against the convergence-time targets of the field-radio work (time to converge /
the noise-free lower bound ≤ 3.8 at σ = 2 dB and ≤ 7 at σ = 4 dB, at a final ratio no
worse than 1.015 / 1.016).

Table 3's groups (targets uniform in [0, 10]², m ∈ {10, 30}, seeds 1…N), eq. (4) with
i.i.d. shadowing σ, 10 readings per second per beacon, p_t and ε known exactly (the
bound is lower than any the drone can reach: it does not know them). The drone circles
the optimal centre c* at radius ρ and altitude z; per target the Fisher information of
its position per second of that orbit is

    F = 10 Hz · (10 ε / (σ ln 10))² · mean over the lap of g gᵀ / D⁴

(g the ground vector to the target, D the 3D distance). After T seconds each target's
error is drawn from N(0, (T F)⁻¹) (``SAMPLES`` draws), the circle of the drawn positions
is computed (Welzl) and the drone, over its centre, sees the farthest true target at
ratio max |ĉ − t| / r. ``T*`` is the least T at which the median of that ratio reaches the
target ratio; reported over the lower bound lb (the straight path to c* at v̄ after the
turn at ū), as T*/lb and (lb + T*)/lb (the drone must first get there).

Orbits: ``view 1.2r`` (ρ = 0.2 r, z = 1.2 r: every target in a footprint ≤ 1.2 × r, as
the ``time within 1.2 × r`` target asks), ``view 1.5r`` (ρ = 0.5 r, z = 1.5 r: the
pursuit strategy's orbit, every target in view) and ``low 2 m`` (ρ = 0.5 r at z_min = 2 m,
the targets out of view most of the lap).
"""

from __future__ import annotations

import argparse
import math
import statistics
from dataclasses import dataclass

import numpy as np

from beacon.motion import motion_for
from groundstation.experiments.channel_runs import ChannelTask, channel_scenario
from groundstation.experiments.runs import lower_bound_s
from shared.geometry import smallest_enclosing_circle

RATE_HZ = 10.0
SAMPLES = 200
LAP_POINTS = 72
TIMES_S = np.geomspace(1.0, 4000.0, 60)
TARGET_RATIO = {2.0: 1.015, 4.0: 1.016}
"""The final ratio (median) the convergence-time targets must keep, per σ (dB)."""
TIME_TARGET = {2.0: 3.8, 4.0: 7.0}
ORBITS: dict[str, tuple[float, float | None]] = {
    "view 1.2r": (0.2, 1.2),
    "view 1.5r": (0.5, 1.5),
    "low 2 m": (0.5, None),
}
"""Name: (orbit radius / r, altitude / r — None: z_min)."""


@dataclass(frozen=True)
class Group:
    targets: np.ndarray
    center: tuple[float, float]
    r: float
    lb_s: float
    exponent: float
    z_min: float


def group(m: int, seed: int) -> Group:
    scenario = channel_scenario(ChannelTask("pursuit", m, seed, "paper σ 2 dB"))
    targets = np.array([motion_for(b).position(0.0) for b in scenario.beacons])
    circle = smallest_enclosing_circle(targets)
    d = scenario.drone
    lb = lower_bound_s(d.start, d.heading_rad, (circle.x, circle.y), d.v_max, d.u_max)
    return Group(
        targets, (circle.x, circle.y), circle.r, lb, scenario.radio.path_loss_exponent, d.z_min_m
    )


def fisher_rate(g: Group, sigma_db: float, radius: float, altitude: float) -> np.ndarray:
    """(m, 2, 2) Fisher information of each target's position per second of the orbit."""
    angles = 2.0 * math.pi * np.arange(LAP_POINTS) / LAP_POINTS
    path = np.column_stack(
        [g.center[0] + radius * np.cos(angles), g.center[1] + radius * np.sin(angles)]
    )
    ground = g.targets[:, None, :] - path[None, :, :]
    d4 = ((ground**2).sum(axis=2) + altitude**2) ** 2
    scale = RATE_HZ * (10.0 * g.exponent / (sigma_db * math.log(10.0))) ** 2
    return scale * np.einsum("kni,knj->kij", ground / d4[:, :, None], ground) / LAP_POINTS


def median_ratio(g: Group, fisher: np.ndarray, t_s: float, draws: np.ndarray) -> float:
    cov = np.linalg.inv(fisher * t_s + 1e-12 * np.eye(2))
    chol = np.linalg.cholesky(cov)
    ratios = []
    for z in draws:
        drawn = g.targets + np.einsum("kij,kj->ki", chol, z)
        c = smallest_enclosing_circle(drawn)
        far = np.hypot(g.targets[:, 0] - c.x, g.targets[:, 1] - c.y).max()
        ratios.append(far / g.r)
    return float(np.median(ratios))


def time_needed(g: Group, fisher: np.ndarray, target: float, seed: int) -> float:
    draws = np.random.default_rng(seed).standard_normal((SAMPLES, len(g.targets), 2))
    for t_s in TIMES_S:
        if median_ratio(g, fisher, float(t_s), draws) <= target:
            return float(t_s)
    return math.inf


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench coverage_limit")
    parser.add_argument("--seeds", type=int, default=10, metavar="N")
    args = parser.parse_args(argv)
    print(
        "centre's Cramér–Rao bound on orbits that keep the targets in view (paper channel,"
        f" p_t and ε known, {RATE_HZ:.0f} Hz per beacon, Table 3 groups, seeds 1–{args.seeds});"
        " T* = least orbit time for the median ratio to reach the target ratio"
    )
    for sigma in (2.0, 4.0):
        goal = TARGET_RATIO[sigma]
        for m in (10, 30):
            groups = [group(m, seed) for seed in range(1, args.seeds + 1)]
            for name, (share, height) in ORBITS.items():
                over, total = [], []
                for seed, g in enumerate(groups, start=1):
                    altitude = g.z_min if height is None else height * g.r
                    f = fisher_rate(g, sigma, share * g.r, altitude)
                    t = time_needed(g, f, goal, seed)
                    over.append(t / g.lb_s)
                    total.append((g.lb_s + t) / g.lb_s)
                print(
                    f"  σ {sigma:.0f} dB m={m:<3} {name:<10} ratio ≤ {goal}: T*/lb median"
                    f" {statistics.median(over):6.2f}, (lb + T*)/lb median"
                    f" {statistics.median(total):6.2f} (target ≤ {TIME_TARGET[sigma]})"
                )


if __name__ == "__main__":
    main()
