"""The static fit on fixed paths over a field radio: ``python -m bench field_paths``.

What the estimator makes of the readings a path collects, with the strategy taken out:
the drone flies a path fixed in advance about the true group's smallest-circle centre,
the tracker (:class:`drone.tracking.GroupTracker`, its static fit) is fed every reading
the field channel gives (``[radio] preset = "field"``: p_t offsets ±3 dB, ε ±0.3,
correlated shadowing 3 dB over 5 m, Rician K 6 dB, integer dBm, 10 % loss), and after
``--duration`` seconds each target's final estimate is judged against the truth: the
position error, and whether the claimed 95 % region (χ²₂ ≤ 5.991 under the fit's
covariance) holds the target.

Paths (v̄ = 0.5 m/s, 10 readings per second per beacon; r the group's Welzl radius):

- ``orbit 2.5 m``: a 2.5 m orbit whose altitude breathes 5–10 m every minute (the kind
  of path an orbiting strategy flies at its navigation altitude);
- ``spiral z``: a spiral from 1 m out to r + 1 m and back, 2 m between laps, at altitude
  z (``--altitudes``, default 5, 3, 2 m).

Table 3's groups (targets uniform in [0, 10]², m ∈ ``--sizes``, seeds 1…``--seeds``).
The paths use the true centre: the figures are those of the estimator on that path, not
of a strategy that must find the centre first.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from drone.tracking import GroupTracker, TrackerConfig
from drone.vehicle import Pose
from shared.channel import BeaconChannel
from shared.geometry import smallest_enclosing_circle
from shared.radio import RadioModel
from shared.scenario import parse_scenario

SPEED_MPS = 0.5
DT_S = 0.1
LAP_GAP_M = 2.0
CHI2_95_2D = 5.991
Path = Callable[[float], tuple[float, float, float]]
"""Mission time → the drone's offset from the centre (x, y) and its altitude."""


@dataclass(frozen=True)
class PathTask:
    path: str
    m: int
    seed: int
    duration_s: float


@dataclass(frozen=True)
class PathOutcome:
    task: PathTask
    errors_m: np.ndarray
    mahalanobis2: np.ndarray


def _orbit(radius: float) -> Path:
    def at(t: float) -> tuple[float, float, float]:
        phi = SPEED_MPS * t / radius
        z = 7.5 - 2.5 * math.cos(2.0 * math.pi * t / 60.0)
        return radius * math.cos(phi), radius * math.sin(phi), z

    return at


def _spiral(r: float, z: float) -> Path:
    """In and out between 1 m and r + 1 m; ρ² grows by gap·v/π per second, so the laps
    are ``LAP_GAP_M`` apart at the drone's speed."""
    inner, outer = 1.0, r + 1.0
    span = outer * outer - inner * inner
    state = {"phi": 0.0, "t": 0.0}

    def at(t: float) -> tuple[float, float, float]:
        phase = (LAP_GAP_M * SPEED_MPS * t / math.pi) % (2.0 * span)
        rho = math.sqrt(inner * inner + (phase if phase < span else 2.0 * span - phase))
        state["phi"] += SPEED_MPS * (t - state["t"]) / rho
        state["t"] = t
        return rho * math.cos(state["phi"]), rho * math.sin(state["phi"]), z

    return at


def _path(name: str, r: float) -> Path:
    if name == "orbit 2.5 m":
        return _orbit(2.5)
    return _spiral(r, float(name.split()[1]))


def run_path(task: PathTask) -> PathOutcome:
    scenario = parse_scenario(
        {
            "mission": {"name": "field-paths", "duration_s": task.duration_s, "seed": task.seed},
            "radio": {"preset": "field", "rate_hz": 10.0},
            "targets": {"count": task.m, "area": [0.0, 0.0, 10.0, 10.0]},
        },
        f"field paths m={task.m} seed={task.seed}",
    )
    radio = scenario.radio
    truth = np.array([b.position for b in scenario.beacons])
    circle = smallest_enclosing_circle(truth)
    channels = [BeaconChannel(radio, task.seed, i) for i in range(task.m)]
    rng = np.random.default_rng([task.seed, 0xF1E1D])
    tracker = GroupTracker(RadioModel.from_config(radio), TrackerConfig())
    path = _path(task.path, circle.r)
    for t in _times(task.duration_s):
        dx, dy, z = path(t)
        x, y = circle.x + dx, circle.y + dy
        for i, channel in enumerate(channels):
            rssi = channel.read((x, y, z), (float(truth[i, 0]), float(truth[i, 1])), rng)
            if rssi is not None and rssi >= radio.sensitivity_dbm:
                tracker.observe(scenario.beacons[i].id, rssi, t)
        tracker.add(Pose(x, y, z, 0.0), None, t)
    snap = tracker.snapshot()
    order = {b.id: i for i, b in enumerate(scenario.beacons)}
    rows = [order[b] for b in snap.ids]
    error = snap.positions - truth[rows]
    distances = np.full(len(rows), np.nan)
    for k, (e, cov) in enumerate(zip(error, snap.cov, strict=True)):
        if np.isfinite(e).all() and np.isfinite(cov).all():
            distances[k] = float(e @ np.linalg.solve(cov, e))
    return PathOutcome(task, np.hypot(error[:, 0], error[:, 1]), distances)


def _times(duration_s: float) -> Iterator[float]:
    for step in range(round(duration_s / DT_S)):
        yield step * DT_S


def _args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench field_paths")
    parser.add_argument("--seeds", type=int, default=3, metavar="N")
    parser.add_argument("--sizes", default="10,30", metavar="M,M")
    parser.add_argument("--altitudes", default="5,3,2", metavar="Z,Z")
    parser.add_argument("--duration", type=float, default=150.0, metavar="S")
    parser.add_argument("--workers", type=int, default=2, metavar="W")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.duration <= 0 or args.workers < 1:
        parser.error("--seeds, --workers must be >= 1 and --duration > 0")
    return args


def main(argv: list[str] | None = None) -> None:
    args = _args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    paths = ["orbit 2.5 m"] + [f"spiral {float(z):g} m" for z in args.altitudes.split(",")]
    tasks = [
        PathTask(p, m, s, args.duration)
        for p in paths
        for m in sizes
        for s in range(1, args.seeds + 1)
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        outcomes = list(pool.map(run_path, tasks))
    print(
        f"the static fit on fixed paths, field preset, {args.duration:.0f} s, m ="
        f" {', '.join(map(str, sizes))} × {args.seeds} seeds (targets × runs per path:"
        f" {sum(sizes) * args.seeds})"
    )
    print(f"  {'path':<14} error median / p90    claimed 95 % holds   md² median (1.39)")
    for p in paths:
        mine = [o for o in outcomes if o.task.path == p]
        errors = np.concatenate([o.errors_m for o in mine])
        md2 = np.concatenate([o.mahalanobis2 for o in mine])
        held = float(np.mean(md2[np.isfinite(md2)] <= CHI2_95_2D))
        print(
            f"  {p:<14} {np.nanmedian(errors):5.2f} / {np.nanpercentile(errors, 90):5.2f} m"
            f"       {100.0 * held:5.1f} %              {np.nanmedian(md2):.2f}"
        )
