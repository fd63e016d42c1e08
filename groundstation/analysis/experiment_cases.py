"""``experiment fig5`` and ``experiment fig7``: the paper's two worked cases, both strategies.

- fig5 (``scenarios/fig5.toml``, 10 static targets): the trajectory with the target
  switches marked (the steps where the farthest beacon by the drone's own ranges
  changes — the paper's Fig. 5 b–d; pursuit does not steer by it, its switches are marked
  all the same), and the largest distance to a target over time (Fig. 6).
- fig7 (``scenarios/fig7.toml``, 10 targets drifting toward +x at 0–0.2 m/s): the
  trajectory and targets at 60 s and 120 s (Fig. 7 b, c), the largest distance over time
  against the current Welzl radius (Fig. 8), and the mean over 60–120 s of their gap —
  noise-free and, over several noise draws of the same group, at σ = 2 dB.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from groundstation.analysis import plots
from groundstation.analysis.experiment_common import (
    Figures,
    Runner,
    Section,
    Settings,
    md_table,
    mean,
    median,
    num,
    xy,
)
from groundstation.analysis.experiment_runs import (
    STRATEGIES,
    CaseTask,
    CaseTrace,
    run_case,
)

FIG5 = "fig5.toml"
FIG7 = "fig7.toml"
SETTLE_M = 0.1
"""``settle``: the time from which the gap stays within this (m)."""
ANNOTATED_SWITCHES = 6


def grid(rows: int, cols: int, width: float, height: float) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, height), dpi=plots.DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def _case_cost(task: CaseTask) -> float:
    return 2.0 if task.sigma_db is None else 1.0


def _max_distance_grid(
    traces: tuple[CaseTrace, ...], figure: str, what: str, converge: bool
) -> tuple[Figure, np.ndarray]:
    """One largest-distance panel per trace (Figs. 6 and 8), titled "FIGURE — strategy: WHAT"."""
    n = len(traces)
    fig, axes = grid(n, 1, 7.0, 3.6 * n)
    for ax, tr in zip(axes[:, 0], traces, strict=True):
        plots.plot_max_distance(
            ax,
            tr.times,
            tr.max_distance,
            tr.welzl[:, 2],
            max_range=(tr.times, tr.max_range),
            converge_time=tr.result.time_to_converge_s if converge else None,
            title=f"{figure} — {tr.strategy}: {what}",
        )
    return fig, axes


# --- Fig. 5 / 6 -----------------------------------------------------------------------


@dataclass(frozen=True)
class Fig5Data:
    traces: tuple[CaseTrace, ...]


def compute_fig5(runner: Runner, strategies: tuple[str, ...] = STRATEGIES) -> Fig5Data:
    tasks = [CaseTask(FIG5, s) for s in strategies]
    return Fig5Data(tuple(runner.map(run_case, tasks, "fig5", _case_cost)))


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


def render_fig5(data: Fig5Data, figures: Figures) -> Section:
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
    fig, _ = _max_distance_grid(
        data.traces, "Fig. 6", "largest distance to a target", converge=True
    )
    plots.save(fig, figures.path("fig6_max_distance"))

    rows = []
    json_runs = {}
    for tr in data.traces:
        r = tr.result
        bound = tr.lower_bound_s
        t_conv = r.time_to_converge_s
        settle = tr.settle_time(SETTLE_M)
        rows.append(
            [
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
        )
        json_runs[tr.strategy] = {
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


# --- Fig. 7 / 8 -----------------------------------------------------------------------


@dataclass(frozen=True)
class Fig7Plan:
    noise_sigma_db: float
    noise_seeds: int
    window: tuple[float, float] = (60.0, 120.0)
    snapshots: tuple[float, ...] = (60.0, 120.0)
    duration_s: float = 120.0
    strategies: tuple[str, ...] = STRATEGIES


def plan_fig7(settings: Settings) -> Fig7Plan:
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


def compute_fig7(p: Fig7Plan, runner: Runner) -> Fig7Data:
    clean = [CaseTask(FIG7, s, window=p.window, duration_s=p.duration_s) for s in p.strategies]
    noisy = [
        CaseTask(FIG7, s, p.noise_sigma_db, k, p.window, p.duration_s)
        for s in p.strategies
        for k in range(1, p.noise_seeds + 1)
    ]
    traces = runner.map(run_case, clean + noisy, "fig7", _case_cost)
    n = len(clean)
    k = p.noise_seeds
    per = tuple(tuple(traces[n + i * k : n + (i + 1) * k]) for i in range(len(p.strategies)))
    return Fig7Data(p, tuple(traces[:n]), per)


def render_fig7(data: Fig7Data, figures: Figures) -> Section:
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

    fig, axes = _max_distance_grid(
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

    rows = []
    json_runs = {}
    for tr in data.clean:
        gaps = data.gaps_noisy(tr.strategy)
        settle = tr.settle_time(SETTLE_M)
        rows.append(
            [
                tr.strategy,
                num(tr.gap_mean, 3, " m"),
                num(settle, 1, " s"),
                num(tr.result.ratio, 4),
                num(mean(gaps), 3, " m"),
                num(median(gaps), 3, " m"),
                num(max(gaps, default=float("nan")), 3, " m"),
            ]
        )
        json_runs[tr.strategy] = {
            "gap_mean_m": tr.gap_mean,
            "settle_s": settle,
            "final_ratio": tr.result.ratio,
            "noisy_gap_mean_m": gaps,
        }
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


def section_fig5(settings: Settings, runner: Runner, figures: Figures) -> tuple[Section, Fig5Data]:
    data = compute_fig5(runner)
    return render_fig5(data, figures), data


def section_fig7(settings: Settings, runner: Runner, figures: Figures) -> tuple[Section, Fig7Data]:
    data = compute_fig7(plan_fig7(settings), runner)
    return render_fig7(data, figures), data
