"""``experiment noise``: shadowing σ = 0, 1, 2, 4 dB on static groups, both strategies.

The static runs of Table 3 (m ∈ {10, 30, 60}, seeds 1…N) with log-normal shadowing of
σ dB on every RSSI sample: ratio median / p95 / max, share converged, median time to
converge. Noisy runs last 400 s (pursuit orbits to gather geometry before it commits and
needs up to ~250 s at 4 dB); noise-free ones last as long as Table 3's (they are the same
runs, made once).
"""

from __future__ import annotations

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
)
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import (
    STRATEGIES,
    StaticOutcome,
    StaticTask,
    run_static,
    static_cost,
)
from groundstation.experiments.summary import FALSE_STOP, StaticSummary, summarize
from groundstation.experiments.table3 import plan as table3_plan


@dataclass(frozen=True)
class NoisePlan:
    sigmas_db: tuple[float, ...]
    sizes: tuple[int, ...]
    seeds: int
    duration_s: float
    clean_duration_s: float
    strategies: tuple[str, ...] = STRATEGIES

    def tasks(self) -> list[StaticTask]:
        return [
            StaticTask(s, m, seed, sigma, self.duration_s if sigma > 0 else self.clean_duration_s)
            for sigma in self.sigmas_db
            for s in self.strategies
            for m in self.sizes
            for seed in range(1, self.seeds + 1)
        ]


def plan(settings: Settings) -> NoisePlan:
    clean = table3_plan(settings).duration_s
    if settings.quick:
        return NoisePlan((0.0, 2.0), (10,), settings.count(20, 1), 60.0, clean)
    return NoisePlan((0.0, 1.0, 2.0, 4.0), (10, 30, 60), settings.count(50, 1), 400.0, clean)


@dataclass(frozen=True)
class NoiseData:
    plan: NoisePlan
    outcomes: tuple[StaticOutcome, ...]

    def of(self, strategy: str, sigma: float, m: int | None = None) -> list[StaticOutcome]:
        return select(self.outcomes, strategy, m, sigma_db=sigma)

    def summary(self, strategy: str, sigma: float, m: int | None = None) -> StaticSummary:
        return summarize(self.of(strategy, sigma, m))


def compute(p: NoisePlan, runner: Runner) -> NoiseData:
    return NoiseData(p, tuple(runner.map(run_static, p.tasks(), "noise", static_cost)))


def _row(label: list[str], sm: StaticSummary) -> list[str]:
    return [
        *label,
        str(sm.runs),
        num(sm.ratio_median, 4),
        num(sm.ratio_p95, 4),
        num(sm.ratio_max, 4),
        f"{pct(sm.converged_share)} ({sm.converged})",
        str(sm.false_stops),
        num(sm.time_median_s, 1),
    ]


HEAD = [
    "runs",
    "ratio median",
    "p95",
    "max",
    "converged",
    "false stops",
    "t converge median (s)",
]


def _plot(data: NoiseData, figures: Figures) -> None:
    p = data.plan
    fig, (top, bottom) = plots.new_figure(7.0, 7.6, rows=2)
    sig = np.array(p.sigmas_db)
    for k, s in enumerate(p.strategies):
        sums = [data.summary(s, x) for x in p.sigmas_db]
        med = np.maximum([sm.ratio_median - 1.0 for sm in sums], 1e-6)
        p95 = np.maximum([sm.ratio_p95 - 1.0 for sm in sums], 1e-6)
        top.plot(sig, med, color=f"C{k}", marker="o", label=f"{s}: median")
        top.plot(sig, p95, color=f"C{k}", marker="^", ls="--", label=f"{s}: p95")
        bottom.plot(
            sig,
            [100.0 * sm.converged_share for sm in sums],
            color=f"C{k}",
            marker="o",
            label=f"{s}: converged",
        )
        bottom.plot(
            sig,
            [100.0 * (sm.converged - sm.false_stops) / sm.runs for sm in sums],
            color=f"C{k}",
            marker="v",
            ls=":",
            label=f"{s}: with ratio ≤ {FALSE_STOP}",
        )
    top.set_yscale("log")
    top.set_ylabel("ratio − 1 (floor 1e-6)")
    top.set_title(
        f"final ratio vs shadowing, m = {', '.join(map(str, p.sizes))} pooled, {p.seeds} seeds each"
    )
    bottom.set_ylabel("converged (%)")
    bottom.set_ylim(-5, 105)
    bottom.set_title("share of runs that converged")
    for ax in (top, bottom):
        ax.set_xlabel("shadowing σ (dB)")
        ax.set_xticks(list(sig))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    plots.save(fig, figures.path("noise_ratio"))


def render(data: NoiseData, figures: Figures) -> Section:
    p = data.plan
    _plot(data, figures)
    pooled = [_row([f"{x:g}", s], data.summary(s, x)) for x in p.sigmas_db for s in p.strategies]
    per_m = [
        _row([f"{x:g}", str(m), s], data.summary(s, x, m))
        for x in p.sigmas_db
        for m in p.sizes
        for s in p.strategies
    ]
    text = "\n".join(
        [
            f"Static groups as in Table 3, m = {', '.join(map(str, p.sizes))}, seeds 1…{p.seeds},"
            f" log-normal shadowing σ on every sample; noisy runs {p.duration_s:.0f} s at most,"
            f" noise-free ones {p.clean_duration_s:.0f} s (Table 3's runs). Converged: the"
            " strategy stopped and reached its altitude; false stops: converged with the ratio"
            f" above {FALSE_STOP}.",
            "",
            "### Pooled over m",
            "",
            md_table(["σ (dB)", "strategy", *HEAD], pooled),
            "",
            "### By m",
            "",
            md_table(["σ (dB)", "m", "strategy", *HEAD], per_m),
            "",
            figures.markdown(),
        ]
    )
    json_data = {
        "plan": {
            "sigmas_db": p.sigmas_db,
            "sizes": p.sizes,
            "seeds": p.seeds,
            "duration_s": p.duration_s,
            "clean_duration_s": p.clean_duration_s,
        },
        "summary": {
            s: {
                f"{x:g}": {"all": data.summary(s, x).as_dict()}
                | {str(m): data.summary(s, x, m).as_dict() for m in p.sizes}
                for x in p.sigmas_db
            }
            for s in p.strategies
        },
        "runs": [
            [
                o.task.strategy,
                o.task.m,
                o.task.seed,
                o.task.sigma_db,
                o.ratio,
                o.converged,
                o.time_to_converge_s,
            ]
            for o in data.outcomes
        ],
    }
    return Section("noise", "Shadowing noise", text, tuple(figures.paths), json_data)


EXPERIMENT = Experiment("noise", plan, compute, render)
