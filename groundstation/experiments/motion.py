"""``experiment motion``: whether the drone finds out, from the RSSI alone, that the group
stops and walks — and keeps every target in view meanwhile. Both strategies.

- ``scenarios/stop_and_go.toml`` (the Fig. 7 group walks 40 s, stops 40 s, walks 40 s):
  the time from the group stopping to the drone hovering over it, converged, and from
  its walking again to the drone following (:func:`shared.coverage.motion_figures`,
  from truth and the drone's modes); noise-free and at σ = 2 dB over noise seeds;
- static random groups (m = 10, σ = 2 dB, 120 s, the drone hovering on to the end once
  converged): the runs in which the drone ever treated the group as moving (false
  detection);
- stop-and-go, ``scenarios/fig7.toml`` (a group that walks throughout) and
  ``scenarios/straggler.toml`` (one walks off and back): the share of time with every
  target in view (after the first full view) and the mean footprint ratio, noise-free
  and at 2 dB.

Pursuit runs twice: as it is, and with ``[drone] after_stop = "cover"`` (a row of its
own). The default size is small (3 seeds per configuration); ``--seeds 50`` is the full
one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import msgspec

from groundstation.experiments.common import (
    Experiment,
    Figures,
    Section,
    Settings,
    md_table,
    mean,
    num,
    pct,
)
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import (
    STRATEGIES,
    CaseTask,
    StaticTask,
    case_scenario,
    static_scenario,
)
from groundstation.simulate import simulate
from shared.scenario import AFTER_STOP

SIGMA_DB = 2.0
STOP_AND_GO = "stop_and_go.toml"
FIG7 = "fig7.toml"
STRAGGLER = "straggler.toml"
CASES = (STOP_AND_GO, FIG7, STRAGGLER)


@dataclass(frozen=True)
class MotionPlan:
    seeds: int
    """Noise seeds per case at σ = 2 dB, and static groups for the false detections."""
    strategies: tuple[str, ...] = STRATEGIES
    covers: tuple[str, ...] = ("pursuit",)
    """Strategies also run with ``[drone] after_stop = "cover"`` (a row of their own)."""


def plan(settings: Settings) -> MotionPlan:
    return MotionPlan(settings.count(3, 1))


@dataclass(frozen=True)
class MotionTask:
    case: str
    """A scenario file of :data:`CASES`, or ``static`` (a random static group)."""
    strategy: str
    sigma_db: float | None = None
    """None: the file's (noise-free)."""
    seed: int | None = None
    """The noise seed (a case) or the group's seed (``static``)."""
    after_stop: str = "gather"
    """``[drone] after_stop`` of the run."""


@dataclass(frozen=True)
class MotionOutcome:
    task: MotionTask
    in_view_share: float | None
    footprint_ratio_mean: float | None
    stop_to_hover_s: float | None
    start_to_follow_s: float | None
    treated_moving: bool
    """The drone treated the group as moving at some step (or it was declared so)."""


def motion_cost(task: MotionTask) -> float:
    return 1.0 if task.sigma_db is None else 1.5


def run_motion(task: MotionTask) -> MotionOutcome:
    if task.case == "static":
        seed = 1 if task.seed is None else task.seed
        sigma = SIGMA_DB if task.sigma_db is None else task.sigma_db
        scenario = static_scenario(StaticTask(task.strategy, 10, seed, sigma))
    else:
        scenario = case_scenario(CaseTask(task.case, task.strategy, task.sigma_db, task.seed))
    drone = msgspec.structs.replace(scenario.drone, after_stop=task.after_stop)
    run = simulate(replace(scenario, drone=drone), task.strategy, to_end=True)
    r = run.result
    return MotionOutcome(
        task, r.in_view_share, r.footprint_ratio_mean, r.stop_to_hover_s, r.start_to_follow_s,
        run.mobile,
    )  # fmt: skip


@dataclass(frozen=True)
class MotionData:
    plan: MotionPlan
    outcomes: tuple[MotionOutcome, ...]

    def of(
        self, case: str, strategy: str, noisy: bool, after_stop: str = "gather"
    ) -> list[MotionOutcome]:
        return [
            o
            for o in self.outcomes
            if o.task.case == case
            and o.task.strategy == strategy
            and o.task.after_stop == after_stop
            and (o.task.sigma_db is not None) == noisy
        ]


def rows_of(p: MotionPlan) -> list[tuple[str, str]]:
    """The table's rows: (strategy, after_stop)."""
    return [(s, a) for s in p.strategies for a in AFTER_STOP if a == "gather" or s in p.covers]


def label(strategy: str, after_stop: str) -> str:
    return strategy if after_stop == "gather" else f"{strategy}, after_stop = {after_stop}"


def tasks(p: MotionPlan) -> list[MotionTask]:
    out: list[MotionTask] = []
    for s, a in rows_of(p):
        for case in CASES:
            out.append(MotionTask(case, s, after_stop=a))
            out += [MotionTask(case, s, SIGMA_DB, k, a) for k in range(1, p.seeds + 1)]
        out += [MotionTask("static", s, SIGMA_DB, k, a) for k in range(1, p.seeds + 1)]
    return out


def compute(p: MotionPlan, runner: Runner) -> MotionData:
    return MotionData(p, tuple(runner.map(run_motion, tasks(p), "motion", motion_cost)))


def _times(values: list[float | None]) -> str:
    """``mean (worst)`` of the times, and how many never happened."""
    got = [v for v in values if v is not None]
    missing = len(values) - len(got)
    if not got:
        return "never" if values else "–"
    text = f"{num(mean(got), 1, ' s')} (max {num(max(got), 1, ' s')})"
    return text + (f", never ×{missing}" if missing else "")


def _share(values: list[float | None]) -> str:
    got = [v for v in values if v is not None]
    if not got:
        return "never all"
    worst = pct(min(got))
    return pct(mean(got)) + f" (min {worst})" + (f", never ×{len(values) - len(got)}"
                                                 if len(got) < len(values) else "")  # fmt: skip


def _ratio(values: list[float | None]) -> str:
    got = [v for v in values if v is not None]
    return f"{num(mean(got), 3)} (max {num(max(got), 3)})" if got else "–"


_HEADER = [
    "strategy",
    "stop → converged, noise-free",
    f"at {SIGMA_DB:g} dB",
    "walk → following, noise-free",
    f"at {SIGMA_DB:g} dB",
    "false detections",
    "stop-and-go in view",
    "stop-and-go footprint ratio",
    "fig7 in view",
    "fig7 footprint ratio",
    "straggler in view",
    "straggler footprint ratio",
]


def _row(data: MotionData, s: str, a: str) -> list[object]:
    """One strategy's row of the table, with ``[drone] after_stop`` = ``a``."""
    sg0, sg2 = data.of(STOP_AND_GO, s, False, a), data.of(STOP_AND_GO, s, True, a)
    static = data.of("static", s, True, a)
    false = sum(o.treated_moving for o in static)
    row: list[object] = [
        label(s, a),
        _times([o.stop_to_hover_s for o in sg0]),
        _times([o.stop_to_hover_s for o in sg2]),
        _times([o.start_to_follow_s for o in sg0]),
        _times([o.start_to_follow_s for o in sg2]),
        f"{false} of {len(static)}",
    ]
    for case in (STOP_AND_GO, FIG7, STRAGGLER):
        c0, c2 = data.of(case, s, False, a), data.of(case, s, True, a)
        row += [
            _share([o.in_view_share for o in c0]) + " / " + _share([o.in_view_share for o in c2]),
            _ratio([o.footprint_ratio_mean for o in c0])
            + " / "
            + _ratio([o.footprint_ratio_mean for o in c2]),
        ]
    return row


def _run_json(o: MotionOutcome) -> dict[str, Any]:
    """One run in the section's data: its task, then its figures."""
    task = {"case": o.task.case, "sigma_db": o.task.sigma_db, "seed": o.task.seed}
    return task | {f.name: getattr(o, f.name) for f in fields(o) if f.name != "task"}


def render(data: MotionData, figures: Figures) -> Section:
    p = data.plan
    rows = [_row(data, s, a) for s, a in rows_of(p)]
    runs = {
        label(s, a): [
            _run_json(o) for o in data.outcomes if (o.task.strategy, o.task.after_stop) == (s, a)
        ]
        for s, a in rows_of(p)
    }
    text = (
        "Motion found from the RSSI alone (the scenario's declaration is the detector's"
        " initial state only). Stop-and-go: `scenarios/stop_and_go.toml` (the Fig. 7"
        " group walks 40 s, stops 40 s, walks 40 s); stop → converged: from the group"
        " stopping (truth) to the drone HOVERING over it; walk → following: from its"
        " walking again to the drone FOLLOWING (or CRUISING). False detections: random"
        f" static groups (m = 10, σ = {SIGMA_DB:g} dB, 120 s, hovering on to the end),"
        " runs in which the drone ever treated the group as moving. In view: the share"
        " of time with every true target in the footprint after the first full view;"
        " footprint ratio: footprint / the true group's Welzl radius, mean over those"
        f" steps (noise-free / σ = {SIGMA_DB:g} dB, noise seeds 1…{p.seeds}; mean, and"
        " the worst run). `never`: the event did not happen before the group changed"
        " again or the mission ended. `after_stop = cover`: `[drone] after_stop` set so"
        " (a group found standing held from the altitude that covers every region,"
        " instead of gathering readings low).\n\n"
    ) + md_table(_HEADER, rows)
    return Section(
        "motion",
        "Motion detected, not declared — stop, walk, straggle",
        text,
        tuple(figures.paths),
        {"plan": {"seeds": p.seeds, "sigma_db": SIGMA_DB}, "runs": runs},
    )


EXPERIMENT = Experiment("motion", plan, compute, render)

__all__ = ["EXPERIMENT", "MotionOutcome", "MotionTask", "run_motion"]
