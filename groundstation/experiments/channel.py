"""``experiment channel``: both strategies on the paper's channel and on a field radio.

Table 3's setup (targets uniform in [0, 10]², start (0, 0) heading 3π/2, Table 2
parameters, 10 Hz RSSI, 400 s missions) over m ∈ {10, 30, 60} × seeds, on each channel
of :data:`~groundstation.experiments.channel_runs.CHANNELS`: the paper's with σ = 0, 2,
4 dB, the field preset and ``hard``. Per configuration and strategy (pooled over m): runs
ending with every true target in view, the footprint's ratio to the Welzl radius and the
drone's, the time to coverage, the time until every target stays in a footprint ≤ 2 × /
≤ 1.2 × the Welzl radius and the time to converge over the noise-free lower bound, the
share of beacon × runs whose truth lies in the drone's claimed 95 % region, the final
position error (and, on the correlated channels, over its Cramér–Rao bound) and the
claimed confidence — beside the field-radio targets.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.analysis import plots
from groundstation.experiments.channel_runs import (
    CHANNELS,
    CHI2_95_2D,
    ChannelOutcome,
    ChannelTask,
    channel_config,
    channel_cost,
    run_channel,
)
from groundstation.experiments.channel_summary import ChannelSummary, outcome_row, summarize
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
from groundstation.experiments.runs import STRATEGIES
from groundstation.experiments.targets import KeyFigure, figure_row, key_markdown, slash

FIELD = "field"
HARD = "hard"
SIGMA = ("paper σ 0 dB", "paper σ 2 dB", "paper σ 4 dB")
CRB_CHANNELS = (FIELD, HARD)
"""Where the runs record their readings and compute the Cramér–Rao bound."""
REFERENCE = "before the field estimator (measured)"


@dataclass(frozen=True)
class ChannelPlan:
    channels: tuple[str, ...]
    sizes: tuple[int, ...]
    seeds: int
    duration_s: float
    strategies: tuple[str, ...] = STRATEGIES

    def tasks(self) -> list[ChannelTask]:
        return [
            ChannelTask(s, m, seed, c, self.duration_s, c in CRB_CHANNELS)
            for c in self.channels
            for s in self.strategies
            for m in self.sizes
            for seed in range(1, self.seeds + 1)
        ]


def plan(settings: Settings) -> ChannelPlan:
    if settings.quick:
        return ChannelPlan(("paper σ 2 dB", FIELD), (10,), settings.count(50, 1), 60.0)
    return ChannelPlan(tuple(CHANNELS), (10, 30, 60), settings.count(50, 1), 400.0)


@dataclass(frozen=True)
class ChannelData:
    plan: ChannelPlan
    outcomes: tuple[ChannelOutcome, ...]

    def of(self, strategy: str, channel: str, m: int | None = None) -> list[ChannelOutcome]:
        return select(self.outcomes, strategy, m, channel=channel)

    def summary(self, strategy: str, channel: str, m: int | None = None) -> ChannelSummary:
        return summarize(self.of(strategy, channel, m))


def compute(p: ChannelPlan, runner: Runner) -> ChannelData:
    return ChannelData(p, tuple(runner.map(run_channel, p.tasks(), "channel", channel_cost)))


# --- the field-radio target table ------------------------------------------------------------


def _nan(value: float | None) -> float:
    return math.nan if value is None else value


Getter = Callable[[ChannelSummary], Sequence[float]]
Row = tuple[str, str, str, str, Getter, Sequence[float], Callable[[Sequence[float]], str], bool]
"""(channel, figure, today, target, values of a summary, limits, format, limits from below)"""

_FIELD_ROWS: tuple[Row, ...] = (
    (FIELD, "field preset: runs ending with every true target in view",
     "1 of 3 groups (at 30 m, ratio 5.2)", "100 %",
     lambda sm: [100.0 * sm.in_view_share], [100.0], slash(0, " %"), True),
    (FIELD, "field preset: footprint ratio median / p95 (at the Cramér–Rao bound of the"
     " readings taken)", "—", "≤ 1.5 / ≤ 2.0",
     lambda sm: [sm.footprint_ratio_median, sm.footprint_ratio_p95,
                 _nan(sm.footprint_bound_median), _nan(sm.footprint_bound_p95)],
     [1.5, 2.0, math.inf, math.inf],
     lambda v: f"{v[0]:.3f} / {v[1]:.3f} ({v[2]:.2f} / {v[3]:.2f})", False),
    (FIELD, "field preset: final position error / Cramér–Rao bound, median (bound median)",
     "—", "≤ 1.5",
     lambda sm: [_nan(sm.error_over_bound_median), _nan(sm.bound_median_m)], [1.5, math.inf],
     lambda v: f"{v[0]:.2f} ({v[1]:.2f} m)", False),
    (FIELD, "field preset: time until every target stays in a footprint ≤ 2 × r, median / lb",
     "never", "≤ 3", lambda sm: [sm.within_over_bound_median["2"]], [3.0], slash(2), False),
    (SIGMA[1], "paper σ = 2 dB: time until every target stays in a footprint ≤ 1.2 × r,"
     " median / lb", "—", "≤ 2.5",
     lambda sm: [sm.within_over_bound_median["1.2"]], [2.5], slash(2), False),
    (HARD, "hard (σ 6 dB over 10 m, offsets ±4 dB): runs ending with every target in view",
     "—", "100 %", lambda sm: [100.0 * sm.in_view_share], [100.0], slash(0, " %"), True),
    (SIGMA[0], "noise-free: converged, ratio median / p95, time to converge / lb",
     "100 %, 1.0000 / 1.0005, 0.97", "the same (to the digits shown)",
     lambda sm: [100.0 * sm.converged_share, sm.ratio_median, sm.ratio_p95,
                 sm.converge_over_bound_median],
     [100.0, 1.00005, 1.00055, 0.975],
     lambda v: f"{v[0]:.0f} %, {v[1]:.4f} / {v[2]:.4f}, {v[3]:.2f}", False),
)  # fmt: skip


def key_figures(
    data: ChannelData, step_s: Mapping[str, tuple[float, float]] | None = None
) -> list[KeyFigure]:
    """The field-radio target rows for the channels run (``step_s``: strategy → mean seconds of
    observe + step at m = 60 and m = 1000)."""
    ss = data.plan.strategies
    have = set(data.plan.channels)
    out: list[KeyFigure] = []
    for channel, figure, today, target, get, limits, fmt, at_least in _FIELD_ROWS:
        if channel in have:
            values = _of(data, channel, get)
            out.append(figure_row(figure, today, target, ss, values, limits, fmt, at_least))
    if FIELD in have:
        out.append(_region_row(data, FIELD))
    if SIGMA[1] in have and SIGMA[2] in have:
        out.append(_converge_row(data))
    if step_s is not None:
        out.append(
            figure_row(
                "compute observe + step, m = 60 / 1000, mean",
                "0.33 / 1.7 ms",
                "≤ 1 / ≤ 5 ms",
                [s for s in ss if s in step_s],
                lambda s: list(step_s[s]),
                [1e-3, 5e-3],
                lambda v: f"{v[0] * 1e3:.2f} / {v[1] * 1e3:.2f} ms",
            )
        )
    return out


def _of(data: ChannelData, channel: str, get: Getter) -> Callable[[str], Sequence[float]]:
    return lambda strategy: get(data.summary(strategy, channel))


def _converge_row(data: ChannelData) -> KeyFigure:
    def get(s: str) -> list[float]:
        two, four = data.summary(s, SIGMA[1]), data.summary(s, SIGMA[2])
        return [
            two.converge_over_bound_median,
            four.converge_over_bound_median,
            two.ratio_median,
            four.ratio_median,
        ]

    return figure_row(
        "paper σ = 2 / 4 dB: time to converge / lb, median (ratio median ≤ 1.015 / 1.016)",
        "7.7 / 13.8",
        "≤ 3.8 / ≤ 7",
        data.plan.strategies,
        get,
        [3.8, 7.0, 1.015, 1.016],
        lambda v: f"{v[0]:.2f} / {v[1]:.2f} (ratio {v[2]:.4f} / {v[3]:.4f})",
    )


def _region_row(data: ChannelData, channel: str) -> KeyFigure:
    values: dict[str, str] = {}
    met: dict[str, bool | None] = {}
    for s in data.plan.strategies:
        sm = data.summary(s, channel)
        if sm.region_share is None:
            values[s], met[s] = "not claimed", False
        else:
            values[s] = f"{100.0 * sm.region_share:.1f} % of {sm.claimed}"
            met[s] = sm.region_share >= 0.95
    return KeyFigure(
        f"{channel} preset: claimed 95 % region holds the truth (beacon × runs)",
        "never claimed",
        "≥ 95 %",
        values,
        met,
    )


# --- the report -------------------------------------------------------------------------

HEAD = [
    "channel",
    "strategy",
    "runs",
    "in view at end",
    "footprint ratio median / p95",
    "at the CRB",
    "ratio median / p95",
    "converged",
    "t converge / lb",
    "t coverage median (s)",
    "t ≤ 2r / lb",
    "t ≤ 1.2r / lb",
    "95 % region holds truth",
    "error median (m)",
    "error / CRB",
    "confidence",
]


def _row(label: Sequence[str], sm: ChannelSummary) -> list[str]:
    w = sm.within_over_bound_median
    region = "not claimed" if sm.region_share is None else f"{pct(sm.region_share)} of {sm.claimed}"
    return [
        *label,
        str(sm.runs),
        pct(sm.in_view_share),
        f"{num(sm.footprint_ratio_median, 3)} / {num(sm.footprint_ratio_p95, 3)}",
        "–" if sm.footprint_bound_median is None else num(sm.footprint_bound_median, 2),
        f"{num(sm.ratio_median, 4)} / {num(sm.ratio_p95, 4)}",
        pct(sm.converged_share),
        num(sm.converge_over_bound_median, 2),
        _time(sm.coverage_s_median, 1),
        _time(w["2"], 2),
        _time(w["1.2"], 2),
        region,
        num(sm.error_median_m, 2),
        "–" if sm.error_over_bound_median is None else num(sm.error_over_bound_median, 2),
        "not claimed" if sm.confidence_median is None else num(sm.confidence_median, 3),
    ]


def _time(value: float, digits: int) -> str:
    return "never" if value == math.inf else num(value, digits)


def _plot(data: ChannelData, figures: Figures) -> None:
    p = data.plan
    fig, (top, bottom) = plots.new_figure(8.0, 7.6, rows=2)
    x = np.arange(len(p.channels))
    width = 0.8 / len(p.strategies)
    for k, s in enumerate(p.strategies):
        shift = (k - (len(p.strategies) - 1) / 2) * width
        for i, c in enumerate(p.channels):
            runs = data.of(s, c)
            ratios = np.array([o.footprint_ratio for o in runs])
            times = np.array([min(o.over_bound(o.time_within_s[0]), 50.0) for o in runs])
            jitter = np.linspace(-0.3, 0.3, len(runs)) * width if len(runs) > 1 else np.zeros(1)
            label = s if i == 0 else None
            top.scatter(x[i] + shift + jitter, ratios, s=6, color=f"C{k}", alpha=0.4, label=label)
            bottom.scatter(x[i] + shift + jitter, times, s=6, color=f"C{k}", alpha=0.4, label=label)
    top.axhline(1.5, color="k", lw=0.6, ls="--", label="target: median ≤ 1.5 (field)")
    top.axhline(2.0, color="k", lw=0.6, ls=":", label="target: p95 ≤ 2.0 (field)")
    top.set_yscale("log")
    top.set_ylabel("footprint radius / Welzl radius")
    top.set_title("final footprint over the optimum (dots: runs)")
    bottom.axhline(3.0, color="k", lw=0.6, ls="--", label="target: median ≤ 3 (field)")
    bottom.set_yscale("log")
    bottom.set_ylabel("t (all in a footprint ≤ 2r) / lower bound; never: 50")
    bottom.set_title("time until every target stays in a footprint ≤ 2 × the Welzl radius")
    for ax in (top, bottom):
        ax.set_xticks(list(x), list(p.channels))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    plots.save(fig, figures.path("channel_footprint_time"))


def render(data: ChannelData, figures: Figures) -> Section:
    p = data.plan
    _plot(data, figures)
    pooled = [_row([c, s], data.summary(s, c)) for c in p.channels for s in p.strategies]
    per_m = [
        _row([f"{c}, m = {m}", s], data.summary(s, c, m))
        for c in p.channels
        for m in p.sizes
        for s in p.strategies
    ]
    configs = [[c, _describe(c), "yes" if c in CRB_CHANNELS else "no"] for c in p.channels]
    text = "\n".join(
        [
            f"Targets uniform in [0, 10]², start (0, 0) heading 3π/2, Table 2 parameters,"
            f" 10 Hz RSSI, at most {p.duration_s:.0f} s per run;"
            f" m = {', '.join(map(str, p.sizes))};"
            f" seeds 1…{p.seeds} (the same groups for every channel and both strategies).",
            "",
            md_table(["configuration", "channel ([radio])", "Cramér–Rao bound"], configs),
            "",
            "Footprint ratio: the final footprint radius over the Welzl radius of the true"
            " targets. Times over the lower bound (the noise-free straight path to the optimum"
            " at v̄ plus the initial turn); a run that never gets there counts as never in the"
            " medians. t ≤ k r: every target stays in a footprint ≤ k × the Welzl radius from"
            f" then on. 95 % region: the truth within Mahalanobis² ≤ {CHI2_95_2D} of the final"
            ' estimate under its claimed covariance; "not claimed": the strategy states no'
            " covariance. Error / CRB: each target's final position error over the Cramér–Rao"
            " bound of (sₓ, s_y, p_t offset, ε offset) for the readings its path collected, under"
            " the channel's correlation (readings binned per 0.25 m of path). At the CRB: the"
            " footprint ratio that would hold every target's 95 % region for an estimator at"
            " that bound, its estimates on the true places (median): what the readings the"
            " path collected allow.",
            "",
            "### Against the field-radio targets",
            "",
            key_markdown(key_figures(data), p.strategies, REFERENCE),
            "",
            "### Pooled over m",
            "",
            md_table(HEAD, pooled),
            "",
            "### By m",
            "",
            md_table(HEAD, per_m),
            "",
            figures.markdown(),
            "",
            "Targets for the figure: field preset footprint ratio median ≤ 1.5,"
            " p95 ≤ 2.0; time until every target stays in a footprint ≤ 2 × r ≤ 3 × the lower"
            " bound (median).",
        ]
    )
    return Section("channel", "A real radio channel", text, tuple(figures.paths), _json(data))


def _json(data: ChannelData) -> dict[str, Any]:
    p = data.plan
    return {
        "plan": {
            "channels": {c: CHANNELS[c] for c in p.channels},
            "sizes": p.sizes,
            "seeds": p.seeds,
            "duration_s": p.duration_s,
        },
        "summary": {
            s: {
                c: {"all": data.summary(s, c).as_dict()}
                | {str(m): data.summary(s, c, m).as_dict() for m in p.sizes}
                for c in p.channels
            }
            for s in p.strategies
        },
        "runs": [outcome_row(o) for o in data.outcomes],
    }


def _describe(name: str) -> str:
    r = channel_config(name)
    parts = [f"σ {r.shadowing_sigma_db:g} dB"]
    if r.shadowing_decorrelation_m > 0:
        parts[0] += f" over {r.shadowing_decorrelation_m:g} m"
    if r.tx_offset_db > 0:
        parts.append(f"p_t ±{r.tx_offset_db:g} dB")
    if r.path_loss_exponent_spread > 0:
        parts.append(f"ε ±{r.path_loss_exponent_spread:g}")
    if not math.isinf(r.fading_k_db):
        parts.append(f"Rician K {r.fading_k_db:g} dB")
    if r.quantization_db > 0:
        parts.append(f"{r.quantization_db:g} dB steps")
    if r.loss_rate > 0:
        parts.append(f"{100 * r.loss_rate:g} % loss")
    if r.sensitivity_dbm > -200:
        parts.append(f"sensitivity {r.sensitivity_dbm:g} dBm")
    return ", ".join(parts)


EXPERIMENT = Experiment("channel", plan, compute, render)
