"""``experiment fig5``: the paper's Figs. 5–6, ten static targets, both strategies.

``scenarios/fig5.toml``: the trajectory with the target switches marked (the steps where
the farthest beacon by the drone's own ranges changes — the paper's Fig. 5 b–d; pursuit
does not steer by it, its switches are marked all the same), and the largest distance to
a target over time (Fig. 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes

from groundstation.analysis import plots
from groundstation.experiments.cases import (
    FIG5,
    SETTLE_M,
    case_cost,
    grid,
    max_distance_grid,
)
from groundstation.experiments.common import (
    Experiment,
    Figures,
    Section,
    Settings,
    md_table,
    num,
    xy,
)
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import STRATEGIES, CaseTask, CaseTrace, run_case

ANNOTATED_SWITCHES = 6


@dataclass(frozen=True)
class Fig5Plan:
    strategies: tuple[str, ...] = STRATEGIES


def plan(settings: Settings) -> Fig5Plan:
    """One noise-free run per strategy, whatever the settings."""
    return Fig5Plan()


@dataclass(frozen=True)
class Fig5Data:
    traces: tuple[CaseTrace, ...]


def compute(p: Fig5Plan, runner: Runner) -> Fig5Data:
    tasks = [CaseTask(FIG5, s) for s in p.strategies]
    return Fig5Data(tuple(runner.map(run_case, tasks, "fig5", case_cost)))


def _switch_text(tr: CaseTrace, limit: int = ANNOTATED_SWITCHES) -> str:
    shown = [f"{tr.times[i]:.1f} s → {tr.farthest[i]}" for i in tr.switches[:limit]]
    more = len(tr.switches) - len(shown)
    return ", ".join(shown) + (f", … {more} more" if more > 0 else "") if shown else "none"


def _mark_switches(ax: Axes, tr: CaseTrace) -> None:
    if not tr.switches:
        return
    idx = np.array(tr.switches)
    ax.scatter(
        tr.xy[idx, 0],
        tr.xy[idx, 1],
        marker="x",
        color="k",
        s=30,
        zorder=4,
        label=f"target switch ({len(idx)})",
    )
    for i in tr.switches[:ANNOTATED_SWITCHES]:
        ax.annotate(
            f"{tr.times[i]:.1f} s",
            tr.xy[i],
            textcoords="offset points",
            xytext=(5, -10),
            fontsize=7,
        )
    ax.legend(fontsize=7, loc="best")


def _plot(data: Fig5Data, figures: Figures) -> None:
    n = len(data.traces)
    fig, axes = grid(1, n, 6.0 * n, 6.0)
    for ax, tr in zip(axes[0], data.traces, strict=True):
        r = tr.result
        circles = [
            plots.CircleSpec(*r.optimal_center, r.optimal_radius_m, "optimum (Welzl)"),
            plots.CircleSpec(
                r.final_position[0],
                r.final_position[1],
                r.radius_m,
                f"{tr.strategy}: final",
                "tab:blue",
                "--",
            ),
        ]
        plots.plot_trajectory(
            ax,
            tr.xy,
            tr.targets[0],
            None,
            circles,
            labels=list(tr.beacon_ids),
            title=f"Fig. 5 — {tr.strategy}",
        )
        _mark_switches(ax, tr)
    plots.save(fig, figures.path("fig5_trajectory"))
    fig, _ = max_distance_grid(data.traces, "Fig. 6", "largest distance to a target", converge=True)
    plots.save(fig, figures.path("fig6_max_distance"))


def _run(tr: CaseTrace) -> tuple[list[str], dict[str, Any]]:
    r = tr.result
    bound = tr.lower_bound_s
    t_conv = r.time_to_converge_s
    settle = tr.settle_time(SETTLE_M)
    row = [
        tr.strategy,
        "yes" if r.converged else "no",
        num(t_conv, 1, " s"),
        num(None if t_conv is None else t_conv / bound, 2),
        num(settle, 1, " s"),
        xy(r.final_position[:2]),
        num(r.radius_m, 3),
        xy(r.optimal_center),
        num(r.optimal_radius_m, 3),
        num(r.ratio, 4),
        _switch_text(tr),
    ]
    run = {
        "converged": r.converged,
        "time_to_converge_s": t_conv,
        "lower_bound_s": bound,
        "raw_switches": tr.raw_switches,
        "settle_s": settle,
        "final_center": r.final_position[:2],
        "final_radius_m": r.radius_m,
        "welzl_center": r.optimal_center,
        "welzl_radius_m": r.optimal_radius_m,
        "ratio": r.ratio,
        "switches": [[float(tr.times[i]), tr.farthest[i]] for i in tr.switches],
    }
    return row, run


def render(data: Fig5Data, figures: Figures) -> Section:
    _plot(data, figures)
    rows = []
    json_runs = {}
    for tr in data.traces:
        row, json_runs[tr.strategy] = _run(tr)
        rows.append(row)
    bound0 = json_runs[data.traces[0].strategy]["lower_bound_s"]
    text = "\n".join(
        [
            "`scenarios/fig5.toml`: 10 static targets (seed 1), start (0, 0) heading 3π/2,"
            " noise-free, 120 s at most. The paper: switches at 18.4, 40.6 and 42.0 s, the centre"
            f" at about 46 s (lower bound here: {bound0:.1f} s)."
            f" Settle: the gap to the optimal radius stays within {SETTLE_M} m from then on.",
            "",
            md_table(
                [
                    "strategy",
                    "converged",
                    "t converge",
                    "t / lower bound",
                    "settle",
                    "final centre",
                    "radius",
                    "Welzl centre",
                    "Welzl radius",
                    "ratio",
                    "target switches (the farthest beacon changes and stays so for 0.5 s)",
                ],
                rows,
            ),
            "",
            figures.markdown(),
        ]
    )
    return Section(
        "fig5",
        "Figs. 5 and 6 — ten static targets",
        text,
        tuple(figures.paths),
        {"runs": json_runs},
    )


EXPERIMENT = Experiment("fig5", plan, compute, render)
