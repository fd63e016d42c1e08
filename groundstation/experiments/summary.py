"""Summaries of many static runs (pure): the figures of Table 3 and of the noise study."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from groundstation.experiments.common import mean, median
from groundstation.experiments.runs import StaticOutcome
from shared.stats import percentile

FALSE_STOP = 1.1
"""A stop with the ratio above this is a false stop (the strategy believed it was done)."""


@dataclass(frozen=True)
class StaticSummary:
    runs: int
    ratio_mean: float
    ratio_median: float
    ratio_p95: float
    ratio_max: float
    converged: int
    converged_share: float
    false_stops: int
    """Runs that converged (stopped, at altitude) with the ratio above :data:`FALSE_STOP`."""
    time_median_s: float
    """Median time to converge of the runs that converged (NaN if none did)."""
    time_over_bound_median: float
    """Median of time to converge / lower bound, over the runs that converged."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize(outcomes: Sequence[StaticOutcome]) -> StaticSummary:
    ratios = [o.ratio for o in outcomes]
    done = [o for o in outcomes if o.converged and o.time_to_converge_s is not None]
    return StaticSummary(
        runs=len(outcomes),
        ratio_mean=mean(ratios),
        ratio_median=median(ratios),
        ratio_p95=percentile(ratios, 95.0),
        ratio_max=max((r for r in ratios if not math.isnan(r)), default=math.nan),
        converged=len(done),
        converged_share=len(done) / len(outcomes) if outcomes else math.nan,
        false_stops=sum(1 for o in done if not o.ratio <= FALSE_STOP),
        time_median_s=median(
            [o.time_to_converge_s for o in done if o.time_to_converge_s is not None]
        ),
        time_over_bound_median=median([o.time_over_bound for o in done]),
    )


def outcome_row(o: StaticOutcome) -> dict[str, Any]:
    """One run for the JSON file."""
    t = o.task
    return {
        "strategy": t.strategy,
        "m": t.m,
        "seed": t.seed,
        "sigma_db": t.sigma_db,
        "duration_s": t.duration_s,
        "ratio": o.ratio,
        "converged": o.converged,
        "time_to_converge_s": o.time_to_converge_s,
        "lower_bound_s": o.lower_bound_s,
        "final_center": o.final_center,
        "final_radius_m": o.final_radius_m,
        "welzl_center": o.welzl_center,
        "welzl_radius_m": o.welzl_radius_m,
    }
