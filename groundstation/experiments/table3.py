"""``experiment table3``: static random groups, m = 10…60, many seeds, both strategies.

Per m and strategy: the paper's Table 3 columns (final centre and radius beside Welzl's)
for one representative group (seed 1), and over all seeds the ratio (largest distance
from the final position to a target / Welzl radius: mean, median, p95, max), the share
of runs that converged (stopped over the centre and reached the altitude), the median
time to converge and the median of time / lower bound (straight line from the start to
the optimal centre at v̄ plus the initial turn toward it at ū).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.analysis import plots
from groundstation.experiments.common import (
    Experiment,
    Figures,
    Section,
    Settings,
    md_table,
    num,
    pct,
    select,
    xy,
)
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import (
    STRATEGIES,
    StaticOutcome,
    StaticTask,
    run_static,
    static_cost,
)
from groundstation.experiments.summary import (
    FALSE_STOP,
    StaticSummary,
    outcome_row,
    summarize,
)

REPRESENTATIVE_SEED = 1
PAPER_TABLE3: dict[int, tuple[tuple[float, float], float, tuple[float, float], float]] = {
    10: ((9.12, 10.21), 5.60, (9.26, 10.30), 5.52),
    20: ((9.04, 9.24), 5.30, (9.28, 9.44), 5.24),
    30: ((8.81, 8.68), 6.58, (8.90, 8.87), 6.50),
    40: ((9.65, 9.05), 6.43, (9.51, 9.01), 6.36),
    50: ((8.91, 8.71), 6.04, (9.28, 9.44), 5.24),
    60: ((9.21, 9.25), 6.47, (9.06, 9.27), 6.38),
}
"""The paper's Table 3: proposed centre, radius; Welzl centre, radius (one run per m)."""


@dataclass(frozen=True)
class Table3Plan:
    sizes: tuple[int, ...]
    seeds: int
    duration_s: float
    strategies: tuple[str, ...] = STRATEGIES

    def tasks(self) -> list[StaticTask]:
        return [
            StaticTask(s, m, seed, 0.0, self.duration_s)
            for s in self.strategies
            for m in self.sizes
            for seed in range(1, self.seeds + 1)
        ]


def plan(settings: Settings) -> Table3Plan:
    if settings.quick:
        return Table3Plan(sizes=(10, 20), seeds=settings.count(50, 2), duration_s=40.0)
    return Table3Plan(sizes=(10, 20, 30, 40, 50, 60), seeds=settings.count(50, 2), duration_s=120.0)


@dataclass(frozen=True)
class Table3Data:
    plan: Table3Plan
    outcomes: tuple[StaticOutcome, ...]

    def of(self, strategy: str, m: int | None = None) -> list[StaticOutcome]:
        return select(self.outcomes, strategy, m)

    def summary(self, strategy: str, m: int | None = None) -> StaticSummary:
        return summarize(self.of(strategy, m))


def compute(p: Table3Plan, runner: Runner) -> Table3Data:
    outcomes = runner.map(run_static, p.tasks(), "table3", static_cost)
    return Table3Data(p, tuple(outcomes))


def _representative(data: Table3Data) -> str:
    p = data.plan
    header = ["m"]
    for s in p.strategies:
        header += [f"{s}: centre", f"{s}: radius"]
    header += [
        "Welzl: centre",
        "Welzl: radius",
        "paper 2022 (its own group): centre, radius / Welzl",
    ]
    rows = []
    for m in p.sizes:
        row: list[str] = [str(m)]
        welzl = None
        for s in p.strategies:
            runs = [o for o in data.of(s, m) if o.task.seed == REPRESENTATIVE_SEED]
            if not runs:
                row += ["–", "–"]
                continue
            o = runs[0]
            welzl = o
            row += [xy(o.final_center), f"{o.final_radius_m:.2f}"]
        row += (
            ["–", "–"] if welzl is None else [xy(welzl.welzl_center), f"{welzl.welzl_radius_m:.2f}"]
        )
        claimed = PAPER_TABLE3.get(m)
        row.append(
            "–"
            if claimed is None
            else f"{xy(claimed[0])}, {claimed[1]:.2f} / {claimed[3]:.2f}"
            f" (ratio ≥ {claimed[1] / claimed[3]:.3f})"
        )
        rows.append(row)
    return md_table(header, rows)


def summary_rows(data: Table3Data, sizes: Sequence[int]) -> list[list[str]]:
    rows = []
    for m in [*sizes, None]:
        for s in data.plan.strategies:
            sm = data.summary(s, m)
            rows.append(
                [
                    "all" if m is None else str(m),
                    s,
                    str(sm.runs),
                    num(sm.ratio_mean, 4),
                    num(sm.ratio_median, 4),
                    num(sm.ratio_p95, 4),
                    num(sm.ratio_max, 4),
                    f"{pct(sm.converged_share)} ({sm.converged})",
                    str(sm.false_stops),
                    num(sm.time_median_s, 1),
                    num(sm.time_over_bound_median, 3),
                ]
            )
    return rows


SUMMARY_HEADER = [
    "m",
    "strategy",
    "runs",
    "ratio mean",
    "median",
    "p95",
    "max",
    "converged",
    "false stops",
    "t converge median (s)",
    "t / lower bound median",
]


def _plot(data: Table3Data, figures: Figures) -> None:
    p = data.plan
    fig, (top, bottom) = plots.new_figure(7.0, 7.6, rows=2)
    width = 2.0
    for k, s in enumerate(p.strategies):
        color = f"C{k}"
        shift = (k - (len(p.strategies) - 1) / 2) * width
        meds, bounds = [], []
        for m in p.sizes:
            runs = data.of(s, m)
            excess = np.maximum(np.array([o.ratio for o in runs]) - 1.0, 1e-6)
            jitter = np.linspace(-0.6, 0.6, len(runs)) if len(runs) > 1 else np.zeros(1)
            top.scatter(m + shift + jitter, excess, s=6, color=color, alpha=0.35)
            meds.append(float(np.median(excess)))
            tb = [o.time_over_bound for o in runs if o.converged]
            if tb:
                bottom.scatter(
                    m + shift + np.linspace(-0.6, 0.6, len(tb)), tb, s=6, color=color, alpha=0.35
                )
            bounds.append(float(np.median(tb)) if tb else np.nan)
        top.plot(np.array(p.sizes) + shift, meds, color=color, marker="o", label=f"{s}: median")
        bottom.plot(
            np.array(p.sizes) + shift, bounds, color=color, marker="o", label=f"{s}: median"
        )
    top.set_yscale("log")
    top.set_ylabel("ratio − 1 (floor 1e-6)")
    top.set_title(f"final ratio to the optimum, {p.seeds} seeds per m (dots: runs)")
    bottom.axhline(1.0, color="k", lw=0.6)
    bottom.set_ylabel("time to converge / lower bound")
    bottom.set_title("time to converge over the lower bound (converged runs)")
    for ax in (top, bottom):
        ax.set_xlabel("number of targets m")
        ax.set_xticks(list(p.sizes))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    plots.save(fig, figures.path("table3_ratio_time"))


def render(data: Table3Data, figures: Figures) -> Section:
    p = data.plan
    _plot(data, figures)
    text = "\n".join(
        [
            f"Targets uniform in [0, 10]², start (0, 0) heading 3π/2, Table 2 parameters,"
            f" noise-free RSSI at 10 Hz, at most {p.duration_s:.0f} s per run;"
            f" m = {', '.join(map(str, p.sizes))}; seeds 1…{p.seeds} (the same groups for"
            " both strategies).",
            "",
            f"### One group per m (seed {REPRESENTATIVE_SEED}), the paper's columns",
            "",
            "Centre: where the drone ended; radius: its largest distance to a target. The"
            " paper's own groups are not ours (its centres near (9, 9) suggest another area);"
            " its ratio is shown for scale.",
            "",
            _representative(data),
            "",
            f"### Over all {p.seeds} seeds",
            "",
            "Converged: stopped over the centre and reached the altitude within the run."
            f" False stops: converged with the ratio above {FALSE_STOP}."
            " Times are medians over the converged runs. Lower bound: the straight"
            " line from the start to the optimal centre at v̄ plus the initial turn toward it at"
            " ū. It is not strict: the drone may turn while it moves, so a run can beat it"
            " (ratios just under 1).",
            "",
            md_table(SUMMARY_HEADER, summary_rows(data, p.sizes)),
            "",
            figures.markdown(),
        ]
    )
    json_data = {
        "plan": {"sizes": p.sizes, "seeds": p.seeds, "duration_s": p.duration_s},
        "summary": {
            s: {str(m): data.summary(s, m).as_dict() for m in p.sizes}
            | {"all": data.summary(s).as_dict()}
            for s in p.strategies
        },
        "runs": [outcome_row(o) for o in data.outcomes],
    }
    return Section("table3", "Table 3 — static groups", text, tuple(figures.paths), json_data)


EXPERIMENT = Experiment("table3", plan, compute, render)
