"""The strategy target table from the experiments' data: each figure, both strategies, the
target beside it and whether it is met. One computation, two presentations: the ``all``
report (Markdown) and ``python -m bench strategies`` (plain text)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from groundstation.experiments.common import md_table, mean
from groundstation.experiments.fig7 import Fig7Data
from groundstation.experiments.noise import NoiseData
from groundstation.experiments.table3 import Table3Data


@dataclass(frozen=True)
class KeyFigure:
    figure: str
    paper: str
    """The paper's own figure: what it claims, and what we measured of it."""
    target: str
    values: dict[str, str]
    met: dict[str, bool | None]


def _within(values: Sequence[float], limits: Sequence[float], at_least: bool) -> bool | None:
    if any(math.isnan(v) for v in values):
        return None
    if at_least:
        return all(v >= lim for v, lim in zip(values, limits, strict=True))
    return all(v <= lim for v, lim in zip(values, limits, strict=True))


def figure_row(
    figure: str,
    paper: str,
    target: str,
    strategies: Sequence[str],
    get: Callable[[str], Sequence[float]],
    limits: Sequence[float],
    fmt: Callable[[Sequence[float]], str],
    at_least: bool = False,
) -> KeyFigure:
    """``limits`` are upper bounds (lower ones with ``at_least``)."""
    values, met = {}, {}
    for s in strategies:
        v = get(s)
        values[s] = fmt(v)
        met[s] = _within(v, limits, at_least)
    return KeyFigure(figure, paper, target, values, met)


def slash(digits: int, unit: str = "") -> Callable[[Sequence[float]], str]:
    def one(x: float) -> str:
        if math.isnan(x):
            return "–"
        return "never" if x == math.inf else f"{x:.{digits}f}{unit}"

    return lambda v: " / ".join(one(x) for x in v)


def key_figures(
    table3: Table3Data | None,
    noise: NoiseData | None,
    fig7: Fig7Data | None,
    step_s: Mapping[str, tuple[float, float]] | None = None,
    strategies: Sequence[str] = ("paper", "pursuit"),
) -> list[KeyFigure]:
    """The rows for the data given (a part left out, or a σ not run, gives no row).

    ``step_s``: strategy → mean compute time of a control step at m = 60 and m = 1000 (s).
    """
    out: list[KeyFigure] = []
    if table3 is not None:
        out += _table3_rows(table3, strategies)
    if noise is not None:
        out += _noise_rows(noise, strategies)
    if fig7 is not None:
        out += _fig7_rows(fig7, strategies)
    if step_s is not None:
        out += _step_rows(step_s, strategies)
    return out


def _table3_rows(table3: Table3Data, strategies: Sequence[str]) -> list[KeyFigure]:
    out: list[KeyFigure] = []
    sizes = table3.plan.sizes
    what = f"m = {sizes[0]}…{sizes[-1]} × {table3.plan.seeds} seeds"
    out.append(
        figure_row(
            f"noise-free static, {what}: runs that converge",
            "few",
            "100 %",
            strategies,
            lambda s: [100.0 * table3.summary(s).converged_share],
            [100.0],
            slash(0, " %"),
            at_least=True,
        )
    )
    out.append(
        figure_row(
            "…ratio median / p95 / max",
            "≈ 1.01–1.02 claimed, 1.18 measured",
            "≤ 1.002 / ≤ 1.005 / ≤ 1.01",
            strategies,
            lambda s: [
                table3.summary(s).ratio_median,
                table3.summary(s).ratio_p95,
                table3.summary(s).ratio_max,
            ],
            [1.002, 1.005, 1.01],
            slash(4),
        )
    )
    out.append(
        figure_row(
            "…time to converge / lower bound, median",
            "≈ 2.8 (Fig. 5: 46 s), ≈ 5.7 measured",
            "≤ 1.15",
            strategies,
            lambda s: [table3.summary(s).time_over_bound_median],
            [1.15],
            slash(3),
        )
    )
    return out


def _noise_rows(noise: NoiseData, strategies: Sequence[str]) -> list[KeyFigure]:
    out: list[KeyFigure] = []
    nsizes = ", ".join(map(str, noise.plan.sizes))
    for sigma, paper, limits in ((2.0, "≥ 1.15", (1.03, 1.06)), (4.0, "≈ 2", (1.07, 1.15))):
        if sigma not in noise.plan.sigmas_db:
            continue
        out.append(
            figure_row(
                f"shadowing σ = {sigma:g} dB, m = {nsizes} × {noise.plan.seeds} seeds:"
                " ratio median / p95",
                paper,
                f"≤ {limits[0]} / ≤ {limits[1]}",
                strategies,
                lambda s, x=sigma: [
                    noise.summary(s, x).ratio_median,  # type: ignore[misc]
                    noise.summary(s, x).ratio_p95,
                ],
                limits,
                slash(4),
            )
        )
    return out


def _fig7_rows(fig7: Fig7Data, strategies: Sequence[str]) -> list[KeyFigure]:
    out: list[KeyFigure] = []
    lo, hi = fig7.plan.window
    out.append(
        figure_row(
            f"mobile (Fig. 7), mean gap {lo:.0f}–{hi:.0f} s, noise-free / "
            f"{fig7.plan.noise_sigma_db:g} dB (mean of {fig7.plan.noise_seeds})",
            "0.76 m",
            "≤ 0.02 m / ≤ 0.3 m",
            strategies,
            lambda s: [fig7.gap_clean(s), mean(fig7.gaps_noisy(s))],
            [0.02, 0.3],
            slash(3, " m"),
        )
    )
    return out


def _step_rows(
    step_s: Mapping[str, tuple[float, float]], strategies: Sequence[str]
) -> list[KeyFigure]:
    out: list[KeyFigure] = []
    out.append(
        figure_row(
            "compute per control step, m = 60 / m = 1000, mean",
            "—",
            "≤ 100 µs / ≤ 2 ms",
            [s for s in strategies if s in step_s],
            lambda s: [step_s[s][0], step_s[s][1]],
            [100e-6, 2e-3],
            lambda v: f"{v[0] * 1e6:.0f} µs / {v[1] * 1e3:.2f} ms",
        )
    )
    return out


def _mark(met: bool | None) -> str:
    return "–" if met is None else ("✓" if met else "✗")


def key_markdown(
    figures: Sequence[KeyFigure], strategies: Sequence[str], reference: str = "paper"
) -> str:
    header = ["figure", reference, *strategies, "target"]
    rows = [
        [f.figure, f.paper]
        + [f"{f.values.get(s, '–')} {_mark(f.met.get(s))}" for s in strategies]
        + [f.target]
        for f in figures
    ]
    return md_table(header, rows)


def key_text(
    figures: Sequence[KeyFigure], strategies: Sequence[str], reference: str = "paper"
) -> str:
    """A plain-text table (for a terminal)."""
    header = ["figure", *strategies, "target", reference]
    rows = [
        [f.figure]
        + [f"{f.values.get(s, '–')} {_mark(f.met.get(s))}" for s in strategies]
        + [f.target, f.paper]
        for f in figures
    ]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(line.rstrip() for line in lines)
