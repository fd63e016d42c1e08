"""``experiment fig4``: how many targets lie on the smallest enclosing circle (Fig. 4).

Pure geometry: for m = 10…90, many random sets of m points uniform in [0, 10]², Welzl's
circle, and the number of points within a tolerance of its boundary. With exact
arithmetic almost every random set has 2 or 3 points on its circle (a fourth one has
probability 0); the paper's higher counts come from a tolerance, so the count is given
for several: "exact" (1e-9·r, the circle's own rounding) and 1 mm … 20 cm (the paper's
stop threshold, the precision at which Algorithm 1 compares ranges).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from groundstation.analysis import plots
from groundstation.experiments.common import Experiment, Figures, Section, Settings, md_table, num
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import OnCircleTask, count_on_circle

TOLERANCES_M = (0.0, 0.001, 0.01, 0.05, 0.2)
MAX_SHOWN = 6
"""Counts of this or more are pooled into one column ("≥ 6")."""
MAIN_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class Fig4Plan:
    sizes: tuple[int, ...]
    sets: int
    tolerances_m: tuple[float, ...] = TOLERANCES_M

    def tasks(self) -> list[OnCircleTask]:
        return [OnCircleTask(m, self.sets, self.tolerances_m) for m in self.sizes]

    @property
    def main_index(self) -> int:
        """Index of :data:`MAIN_TOLERANCE_M` in ``tolerances_m`` (the first if absent)."""
        tols = self.tolerances_m
        return tols.index(MAIN_TOLERANCE_M) if MAIN_TOLERANCE_M in tols else 0


def plan(settings: Settings) -> Fig4Plan:
    sizes = (10, 50, 90) if settings.quick else tuple(range(10, 91, 10))
    return Fig4Plan(sizes=sizes, sets=settings.count(1000, 30))


@dataclass(frozen=True)
class Fig4Data:
    plan: Fig4Plan
    counts: tuple[tuple[tuple[int, ...], ...], ...]
    """[size][tolerance][set] → number of points on the circle."""

    def distribution(self, tol_index: int, m: int | None = None) -> dict[int, float]:
        """P(count = k) for k = 1 … MAX_SHOWN (the last: ≥ MAX_SHOWN), over m or pooled."""
        pooled: Counter[int] = Counter()
        for size, per_tol in zip(self.plan.sizes, self.counts, strict=True):
            if m is None or size == m:
                pooled.update(min(c, MAX_SHOWN) for c in per_tol[tol_index])
        total = sum(pooled.values())
        return {k: pooled[k] / total if total else 0.0 for k in range(1, MAX_SHOWN + 1)}


def compute(p: Fig4Plan, runner: Runner) -> Fig4Data:
    counts = runner.map(count_on_circle, p.tasks(), "fig4", lambda t: float(t.m))
    return Fig4Data(p, tuple(counts))


def _label(tol: float) -> str:
    if tol == 0.0:
        return "exact (1e-9·r)"
    return f"{tol * 1000:g} mm" if tol < 0.01 else f"{tol * 100:g} cm"


def _head() -> list[str]:
    return [f"P({k})" if k < MAX_SHOWN else f"P(≥{MAX_SHOWN})" for k in range(2, MAX_SHOWN + 1)]


def _plot(data: Fig4Data, figures: Figures) -> None:
    p = data.plan
    fig, (top, bottom) = plots.new_figure(7.0, 7.6, rows=2)
    ks = list(range(2, MAX_SHOWN + 1))
    width = 0.8 / len(p.tolerances_m)
    for i, tol in enumerate(p.tolerances_m):
        dist = data.distribution(i)
        top.bar(
            np.array(ks) + (i - (len(p.tolerances_m) - 1) / 2) * width,
            [dist[k] for k in ks],
            width,
            label=_label(tol),
            color=f"C{i}",
        )
    top.set_xticks(ks, [str(k) if k < MAX_SHOWN else f"≥{k}" for k in ks])
    top.set_xlabel("number of targets on the smallest circle")
    top.set_ylabel("probability")
    top.set_title(
        f"Fig. 4: on-circle targets, m = {p.sizes[0]}…{p.sizes[-1]} pooled,"
        f" {p.sets} sets per m, by tolerance"
    )
    top.legend(fontsize=7)
    main = p.main_index
    bottom_stack = np.zeros(len(p.sizes))
    for k in ks:
        share = np.array([data.distribution(main, m)[k] for m in p.sizes])
        bottom.bar(
            p.sizes,
            share,
            6.0,
            bottom=bottom_stack,
            label=str(k) if k < MAX_SHOWN else f"≥{k}",
            color=f"C{k}",
        )
        bottom_stack += share
    bottom.set_xticks(list(p.sizes))
    bottom.set_xlabel("number of targets m")
    bottom.set_ylabel("probability")
    bottom.set_title(f"by m, tolerance {_label(p.tolerances_m[main])}")
    bottom.set_ylim(0.0, 1.2)
    bottom.legend(fontsize=7, title="on circle", ncol=len(ks), loc="upper center")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3, axis="y")
    plots.save(fig, figures.path("fig4_on_circle"))


def render(data: Fig4Data, figures: Figures) -> Section:
    p = data.plan
    _plot(data, figures)
    pooled = []
    for i, tol in enumerate(p.tolerances_m):
        dist = data.distribution(i)
        pooled.append(
            [_label(tol)] + [num(dist[k], 3) for k in range(2, MAX_SHOWN + 1)] + [num(dist[1], 3)]
        )
    main = p.main_index
    by_m = [
        [str(m)] + [num(data.distribution(main, m)[k], 3) for k in range(2, MAX_SHOWN + 1)]
        for m in p.sizes
    ]
    text = "\n".join(
        [
            f"m = {', '.join(map(str, p.sizes))}; {p.sets} random sets of m points uniform in"
            " [0, 10]² per m (seeded by m); Welzl's circle; a point is on the circle when its"
            " distance to the boundary is within the tolerance. The paper reads P(2 or 3) ≈ 0.9,"
            " P(≤ 4) ≈ 0.95, P(> 5) ≈ 0, hence k = 5 estimates.",
            "",
            "### Pooled over m, by tolerance",
            "",
            md_table(["tolerance", *_head(), "P(1)"], pooled),
            "",
            f"### By m, tolerance {_label(p.tolerances_m[main])}",
            "",
            md_table(["m", *_head()], by_m),
            "",
            figures.markdown(),
        ]
    )
    json_data = {
        "plan": {"sizes": p.sizes, "sets": p.sets, "tolerances_m": p.tolerances_m},
        "pooled": {_label(t): data.distribution(i) for i, t in enumerate(p.tolerances_m)},
        "by_m": {
            str(m): {_label(t): data.distribution(i, m) for i, t in enumerate(p.tolerances_m)}
            for m in p.sizes
        },
    }
    return Section(
        "fig4", "Fig. 4 — targets on the smallest circle", text, tuple(figures.paths), json_data
    )


EXPERIMENT = Experiment("fig4", plan, compute, render)
