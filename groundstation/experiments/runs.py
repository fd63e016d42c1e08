"""The measurements of the experiments, each a pure function of a frozen task.

- :func:`run_static`: one simulated mission over a random static group (Table 3 and the
  noise study): targets uniform in [0, 10]², start (0, 0) heading 3π/2, the Table 2
  parameters (the scenario defaults), RSSI at 10 Hz with shadowing σ.
- :func:`run_case`: one simulated mission of a scenario file (Figs. 5–8), with the whole
  trace and, per step, the true largest distance to a target and the current optimum
  (Welzl's circle of the targets where they are at that step).
- :func:`count_on_circle`: Fig. 4's geometry: how many of m random points lie on their
  smallest enclosing circle, within each tolerance.

They run in worker processes (:class:`~groundstation.experiments.common.Runner`);
every random draw is seeded from the task, so a task gives the same answer anywhere.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import msgspec
import numpy as np

from groundstation.experiments.common import ExperimentError
from groundstation.simulate import simulate
from shared.geometry import smallest_enclosing_circle
from shared.result import MissionResult
from shared.scenario import Scenario, load_scenario, parse_scenario

AREA = (0.0, 0.0, 10.0, 10.0)
START = (0.0, 0.0)
HEADING_RAD = 1.5 * math.pi
SCENARIOS_DIR = Path(__file__).resolve().parents[2] / "scenarios"
SWITCH_HOLD_S = 0.5
"""A target switch counts when the new farthest beacon stays the farthest this long."""
STRATEGIES = ("paper", "pursuit")
"""Both strategies, the paper's first (the reference), ours second."""


def lower_bound_s(
    start: tuple[float, float],
    heading: float,
    goal: tuple[float, float],
    v_max: float,
    u_max: float,
) -> float:
    """Least time to reach ``goal``: straight line at v̄ plus the initial turn toward it at ū."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    dist = math.hypot(dx, dy)
    if dist == 0.0:
        return 0.0
    turn = abs((math.atan2(dy, dx) - heading + math.pi) % (2.0 * math.pi) - math.pi)
    return dist / v_max + turn / u_max


# --- static random groups -------------------------------------------------------------


@dataclass(frozen=True)
class StaticTask:
    strategy: str
    m: int
    seed: int
    sigma_db: float = 0.0
    duration_s: float = 120.0


def static_cost(task: StaticTask) -> float:
    """Rough relative run time (longest first packs the pool better)."""
    slow = 4.0 if task.strategy == "paper" and task.sigma_db == 0.0 else 1.0
    return slow * task.duration_s * (10.0 + task.m) * (1.0 + task.sigma_db)


def static_scenario(task: StaticTask) -> Scenario:
    data = {
        "mission": {"name": "experiment", "duration_s": task.duration_s, "seed": task.seed},
        "drone": {"start": list(START), "heading_rad": HEADING_RAD, "strategy": task.strategy},
        "radio": {"shadowing_sigma_db": task.sigma_db, "rate_hz": 10.0},
        "targets": {"count": task.m, "area": list(AREA)},
    }
    return parse_scenario(data, f"experiment m={task.m} seed={task.seed} σ={task.sigma_db}")


@dataclass(frozen=True)
class StaticOutcome:
    task: StaticTask
    ratio: float
    """Largest distance from the final position to a target / Welzl radius (NaN: no optimum)."""
    converged: bool
    time_to_converge_s: float | None
    lower_bound_s: float
    final_center: tuple[float, float]
    """Where the drone ended (the centre of the strategy's circle)."""
    final_radius_m: float
    welzl_center: tuple[float, float]
    welzl_radius_m: float
    final_time_s: float

    @property
    def time_over_bound(self) -> float:
        if self.time_to_converge_s is None or self.lower_bound_s <= 0.0:
            return math.nan
        return self.time_to_converge_s / self.lower_bound_s


def run_static(task: StaticTask) -> StaticOutcome:
    scenario = static_scenario(task)
    run = simulate(scenario)
    r = run.result
    d = scenario.drone
    return StaticOutcome(
        task=task,
        ratio=math.nan if r.ratio is None else r.ratio,
        converged=r.converged,
        time_to_converge_s=r.time_to_converge_s,
        lower_bound_s=lower_bound_s(d.start, d.heading_rad, r.optimal_center, d.v_max, d.u_max),
        final_center=(r.final_position[0], r.final_position[1]),
        final_radius_m=r.radius_m,
        welzl_center=r.optimal_center,
        welzl_radius_m=r.optimal_radius_m,
        final_time_s=r.final_time_s,
    )


# --- scenario files: the whole trace --------------------------------------------------


@dataclass(frozen=True)
class CaseTask:
    scenario: str
    """File name in ``scenarios/`` (or a path)."""
    strategy: str
    sigma_db: float | None = None
    """Shadowing σ; None: the file's."""
    noise_seed: int | None = None
    """Mission seed for the noise draws only (the targets stay the file's); None: the file's."""
    window: tuple[float, float] = (60.0, 120.0)
    """Time window of :attr:`CaseTrace.gap_mean`."""
    duration_s: float | None = None
    """Mission duration; None: the file's."""


def case_scenario(task: CaseTask) -> Scenario:
    path = Path(task.scenario)
    if not path.is_absolute() and not path.exists():
        path = SCENARIOS_DIR / task.scenario
    if not path.is_file():
        raise ExperimentError("scenario", str(path), "is not a file")
    scenario = load_scenario(path)
    if task.sigma_db is not None:
        scenario = replace(
            scenario,
            radio=msgspec.structs.replace(scenario.radio, shadowing_sigma_db=task.sigma_db),
        )
    if task.duration_s is not None:
        scenario = replace(
            scenario, mission=msgspec.structs.replace(scenario.mission, duration_s=task.duration_s)
        )
    if task.noise_seed is not None:
        # replace, not with_seed: the group stays the one drawn from the file's seed.
        scenario = replace(
            scenario, mission=msgspec.structs.replace(scenario.mission, seed=task.noise_seed)
        )
    return scenario


@dataclass(frozen=True)
class CaseTrace:
    task: CaseTask
    strategy: str
    mobile: bool
    beacon_ids: tuple[str, ...]
    times: np.ndarray
    xy: np.ndarray
    """(n, 2) the drone's true position."""
    targets: np.ndarray
    """(n, m, 2) true target positions."""
    max_distance: np.ndarray
    """(n,) largest 2D distance from the drone to a target."""
    welzl: np.ndarray
    """(n, 3) the current optimum: Welzl's circle (x, y, r) of the targets at each step."""
    max_range: np.ndarray
    """(n,) the drone's own largest range estimate."""
    farthest: tuple[str | None, ...]
    switches: tuple[int, ...]
    """Steps at which the farthest beacon (by the drone's ranges) changes to one that then
    stays the farthest for :data:`SWITCH_HOLD_S` (ties at the centre flicker every step)."""
    raw_switches: int
    """Every step-to-step change of the farthest beacon."""
    result: MissionResult
    stop_time_s: float | None
    lower_bound_s: float
    """From the start to the final optimal centre (see :func:`lower_bound_s`)."""

    @property
    def gap(self) -> np.ndarray:
        """Largest distance minus the current optimal radius (m)."""
        out: np.ndarray = self.max_distance - self.welzl[:, 2]
        return out

    @property
    def gap_mean(self) -> float:
        """Mean of :attr:`gap` over ``task.window`` (NaN if the run does not cover it)."""
        lo, hi = self.task.window
        mask = (self.times >= lo - 1e-9) & (self.times <= hi + 1e-9)
        if not mask.any() or self.times[-1] < hi - 1e-9:
            return math.nan
        return float(np.mean(self.gap[mask]))

    def settle_time(self, threshold_m: float) -> float:
        """First time from which :attr:`gap` stays at or below ``threshold_m`` (NaN: never)."""
        above = np.flatnonzero(self.gap > threshold_m)
        if len(above) == 0:
            return float(self.times[0])
        if above[-1] == len(self.times) - 1:
            return math.nan
        return float(self.times[above[-1] + 1])

    def index_at(self, t: float) -> int:
        return min(int(np.searchsorted(self.times, t - 1e-9)), len(self.times) - 1)


def target_switches(farthest: Sequence[str | None], hold: int) -> tuple[int, ...]:
    """Steps where the farthest beacon changes to one that stays it for ``hold`` steps."""
    out: list[int] = []
    current = next((f for f in farthest if f is not None), None)
    for i, f in enumerate(farthest):
        if f is None or f == current:
            continue
        if all(g == f for g in farthest[i : i + hold]) and i + hold <= len(farthest):
            out.append(i)
            current = f
    return tuple(out)


def run_case(task: CaseTask) -> CaseTrace:
    scenario = case_scenario(task)
    run = simulate(scenario, task.strategy)
    d = scenario.drone
    xy = run.poses[:, :2]
    dist = np.hypot(run.targets[:, :, 0] - xy[:, None, 0], run.targets[:, :, 1] - xy[:, None, 1])
    welzl = np.array([tuple(smallest_enclosing_circle(pts)) for pts in run.targets])
    farthest = run.farthest
    hold = max(1, round(SWITCH_HOLD_S / scenario.mission.dt_s))
    return CaseTrace(
        task=task,
        strategy=run.strategy,
        mobile=run.mobile,
        beacon_ids=run.beacon_ids,
        times=run.times,
        xy=xy,
        targets=run.targets,
        max_distance=dist.max(axis=1),
        welzl=welzl,
        max_range=run.max_range,
        farthest=farthest,
        switches=target_switches(farthest, hold),
        raw_switches=sum(
            1 for a, b in itertools.pairwise(farthest) if a is not None and b is not None and a != b
        ),
        result=run.result,
        stop_time_s=run.stop_time_s,
        lower_bound_s=lower_bound_s(
            d.start, d.heading_rad, run.result.optimal_center, d.v_max, d.u_max
        ),
    )


# --- Fig. 4: points on the smallest circle --------------------------------------------


@dataclass(frozen=True)
class OnCircleTask:
    m: int
    sets: int
    tolerances_m: tuple[float, ...]
    """0 means "exact": 1e-9·r (the rounding of the circle's own computation)."""


def count_on_circle(task: OnCircleTask) -> tuple[tuple[int, ...], ...]:
    """Per tolerance, the number of points on the circle of each random set."""
    rng = np.random.default_rng([0xF164, task.m])
    x0, y0, x1, y1 = AREA
    counts: list[list[int]] = [[] for _ in task.tolerances_m]
    for _ in range(task.sets):
        pts = np.column_stack((rng.uniform(x0, x1, task.m), rng.uniform(y0, y1, task.m)))
        c = smallest_enclosing_circle(pts)
        off = np.abs(np.hypot(pts[:, 0] - c.x, pts[:, 1] - c.y) - c.r)
        for row, tol in zip(counts, task.tolerances_m, strict=True):
            row.append(int(np.count_nonzero(off <= (tol if tol > 0 else 1e-9 * max(c.r, 1.0)))))
    return tuple(tuple(row) for row in counts)
