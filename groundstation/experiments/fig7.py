"""``experiment fig7``: the paper's Figs. 7–8, ten moving targets, both strategies.

``scenarios/fig7.toml`` (10 targets drifting toward +x at 0–0.2 m/s): the trajectory and
targets at 60 s and 120 s (Fig. 7 b, c), the largest distance over time against the
current Welzl radius (Fig. 8), and the mean over 60–120 s of their gap — noise-free and,
over several noise draws of the same group, at σ = 2 dB.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.analysis import plots
from groundstation.experiments.cases import (
    FIG7,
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
    mean,
    median,
    num,
)
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import STRATEGIES, CaseTask, CaseTrace, run_case


@dataclass(frozen=True)
class Fig7Plan:
    noise_sigma_db: float
    noise_seeds: int
    window: tuple[float, float] = (60.0, 120.0)
    snapshots: tuple[float, ...] = (60.0, 120.0)
    duration_s: float = 120.0
    strategies: tuple[str, ...] = STRATEGIES


def plan(settings: Settings) -> Fig7Plan:
    seeds = settings.count(20, 1)
    if settings.quick:
        return Fig7Plan(2.0, seeds, window=(30.0, 60.0), snapshots=(30.0, 60.0), duration_s=60.0)
    return Fig7Plan(2.0, seeds)


@dataclass(frozen=True)
class Fig7Data:
    plan: Fig7Plan
    clean: tuple[CaseTrace, ...]
    noisy: tuple[tuple[CaseTrace, ...], ...]
    """Per strategy, one trace per noise seed."""

    def gap_clean(self, strategy: str) -> float:
        return next(t.gap_mean for t in self.clean if t.strategy == strategy)

    def gaps_noisy(self, strategy: str) -> list[float]:
        i = self.plan.strategies.index(strategy)
        return [t.gap_mean for t in self.noisy[i]]


def compute(p: Fig7Plan, runner: Runner) -> Fig7Data:
    clean = [CaseTask(FIG7, s, window=p.window, duration_s=p.duration_s) for s in p.strategies]
    noisy = [
        CaseTask(FIG7, s, p.noise_sigma_db, k, p.window, p.duration_s)
        for s in p.strategies
        for k in range(1, p.noise_seeds + 1)
    ]
    traces = runner.map(run_case, clean + noisy, "fig7", case_cost)
    n = len(clean)
    k = p.noise_seeds
    per = tuple(tuple(traces[n + i * k : n + (i + 1) * k]) for i in range(len(p.strategies)))
    return Fig7Data(p, tuple(traces[:n]), per)


def _plot(data: Fig7Data, figures: Figures) -> None:
    p = data.plan
    n = len(data.clean)
    fig, axes = grid(n, len(p.snapshots), 5.6 * len(p.snapshots), 5.4 * n)
    for row, tr in zip(axes, data.clean, strict=True):
        for ax, t in zip(row, p.snapshots, strict=True):
            i = tr.index_at(t)
            c = tr.welzl[i]
            plots.plot_trajectory(
                ax,
                tr.xy[: i + 1],
                tr.targets[0],
                tr.targets[i],
                [plots.CircleSpec(float(c[0]), float(c[1]), float(c[2]), "optimum now (Welzl)")],
                target_tracks=[tr.targets[: i + 1, j] for j in range(tr.targets.shape[1])],
                title=f"Fig. 7 — {tr.strategy} at {tr.times[i]:.0f} s",
            )
    plots.save(fig, figures.path("fig7_trajectory"))

    fig, axes = max_distance_grid(
        data.clean, "Fig. 8", "largest distance vs current optimum", converge=False
    )
    for ax in axes[:, 0]:
        ax.axvspan(*p.window, color="tab:gray", alpha=0.12)
    plots.save(fig, figures.path("fig8_max_distance"))

    fig, (ax,) = plots.new_figure(7.0, 4.2)
    for k, tr in enumerate(data.clean):
        ax.plot(tr.times, tr.gap, color=f"C{k}", lw=1.3, label=f"{tr.strategy}: noise-free")
        runs = data.noisy[k]
        if runs:
            length = min(len(r.times) for r in runs)
            stack = np.array([r.gap[:length] for r in runs])
            ax.plot(
                runs[0].times[:length],
                np.median(stack, axis=0),
                color=f"C{k}",
                ls="--",
                lw=1.0,
                label=f"{tr.strategy}: {p.noise_sigma_db:g} dB, median of {len(runs)}",
            )
    ax.axvspan(*p.window, color="tab:gray", alpha=0.12, label="metric window")
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("max distance − current Welzl radius (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Fig. 8 gap: largest distance over the current optimum")
    plots.save(fig, figures.path("fig8_gap"))


def _run(data: Fig7Data, tr: CaseTrace) -> tuple[list[str], dict[str, Any]]:
    gaps = data.gaps_noisy(tr.strategy)
    settle = tr.settle_time(SETTLE_M)
    row = [
        tr.strategy,
        num(tr.gap_mean, 3, " m"),
        num(settle, 1, " s"),
        num(tr.result.ratio, 4),
        num(mean(gaps), 3, " m"),
        num(median(gaps), 3, " m"),
        num(max(gaps, default=float("nan")), 3, " m"),
    ]
    run = {
        "gap_mean_m": tr.gap_mean,
        "settle_s": settle,
        "final_ratio": tr.result.ratio,
        "noisy_gap_mean_m": gaps,
    }
    return row, run


def render(data: Fig7Data, figures: Figures) -> Section:
    p = data.plan
    _plot(data, figures)
    rows = []
    json_runs = {}
    for tr in data.clean:
        row, json_runs[tr.strategy] = _run(data, tr)
        rows.append(row)
    lo, hi = p.window
    text = "\n".join(
        [
            "`scenarios/fig7.toml`: 10 targets (seed 1) drifting toward +x at 0–0.2 m/s each,"
            f" start (0, 0) heading 3π/2, {p.duration_s:.0f} s. Gap: the drone's largest"
            " distance to a target"
            f" minus the radius of Welzl's circle of the targets at that instant, mean over"
            f" {lo:.0f}–{hi:.0f} s (the paper's Fig. 8 ≈ 0.76 m). Noisy: the same group,"
            f" σ = {p.noise_sigma_db:g} dB, noise seeds 1…{p.noise_seeds}. Settle: the gap stays"
            f" within {SETTLE_M} m from then on (the paper: ≈ 50 s to the centre).",
            "",
            md_table(
                [
                    "strategy",
                    f"gap {lo:.0f}–{hi:.0f} s, noise-free",
                    "settle",
                    f"ratio at {p.duration_s:.0f} s",
                    f"gap at {p.noise_sigma_db:g} dB: mean",
                    "median",
                    "max",
                ],
                rows,
            ),
            "",
            figures.markdown(),
        ]
    )
    return Section(
        "fig7",
        "Figs. 7 and 8 — ten moving targets",
        text,
        tuple(figures.paths),
        {
            "plan": {
                "noise_sigma_db": p.noise_sigma_db,
                "noise_seeds": p.noise_seeds,
                "window": p.window,
                "duration_s": p.duration_s,
            },
            "runs": json_runs,
        },
    )


EXPERIMENT = Experiment("fig7", plan, compute, render)
