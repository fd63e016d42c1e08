"""Summaries of many channel runs (pure): the figures of ``experiment channel``."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

from groundstation.experiments.channel_runs import CHI2_95_2D, WITHIN, ChannelOutcome
from groundstation.experiments.common import median
from shared.stats import percentile


@dataclass(frozen=True)
class ChannelSummary:
    runs: int
    in_view_share: float
    """Runs that end with every true target in the footprint."""
    footprint_ratio_median: float
    footprint_ratio_p95: float
    footprint_bound_median: float | None
    footprint_bound_p95: float | None
    """The footprint ratio an estimator at the Cramér–Rao bound of each run's readings
    would need (None: no bound computed)."""
    ratio_median: float
    ratio_p95: float
    converged_share: float
    converge_over_bound_median: float
    """Time to converge / lower bound over the runs that converged (NaN: none did)."""
    coverage_s_median: float
    """Time to coverage; a run never covered counts as inf (so the median shows it)."""
    coverage_over_bound_median: float
    within_over_bound_median: dict[str, float]
    """Per bound k (``"2"``, ``"1.2"``): time until every target stays in a footprint ≤ k × r,
    over the lower bound, median (never: inf)."""
    claimed: int
    """Beacon × runs whose final estimate has a covariance."""
    beacons: int
    region_share: float | None
    """Share of the claimed whose truth lies in the claimed 95 % region; None: none claimed."""
    error_median_m: float
    error_over_bound_median: float | None
    """Final position error / Cramér–Rao bound, median over beacon × runs (None: no bound)."""
    bound_median_m: float | None
    confidence_median: float | None
    """The drone's claimed confidence at the end, median over the runs that claim one."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def summarize(outcomes: Sequence[ChannelOutcome]) -> ChannelSummary:
    n = len(outcomes)
    done = [o for o in outcomes if o.converged]
    d2 = [d for o in outcomes for d in o.mahalanobis2 if d is not None]
    errors = [e for o in outcomes for e in o.errors_m]
    pairs = [
        (e, b)
        for o in outcomes
        for e, b in zip(o.errors_m, o.bounds_m, strict=False)
        if math.isfinite(e) and 0.0 < b < math.inf
    ]
    bounds = [b for o in outcomes for b in o.bounds_m]
    claims = [o.confidence for o in outcomes if o.confidence is not None]
    needs = [o.footprint_bound for o in outcomes if not math.isnan(o.footprint_bound)]
    return ChannelSummary(
        runs=n,
        in_view_share=_share(sum(o.in_view for o in outcomes), n),
        footprint_ratio_median=median([o.footprint_ratio for o in outcomes]),
        footprint_ratio_p95=percentile([o.footprint_ratio for o in outcomes], 95.0),
        footprint_bound_median=median(needs) if needs else None,
        footprint_bound_p95=percentile(needs, 95.0) if needs else None,
        ratio_median=median([o.ratio for o in outcomes]),
        ratio_p95=percentile([o.ratio for o in outcomes], 95.0),
        converged_share=_share(len(done), n),
        converge_over_bound_median=median([o.over_bound(o.time_to_converge_s) for o in done]),
        coverage_s_median=median(
            [math.inf if o.time_to_coverage_s is None else o.time_to_coverage_s for o in outcomes]
        ),
        coverage_over_bound_median=median([o.over_bound(o.time_to_coverage_s) for o in outcomes]),
        within_over_bound_median={
            f"{k:g}": median([o.over_bound(o.time_within_s[i]) for o in outcomes])
            for i, k in enumerate(WITHIN)
        },
        claimed=len(d2),
        beacons=sum(len(o.mahalanobis2) for o in outcomes),
        region_share=_share(sum(d <= CHI2_95_2D for d in d2), len(d2)) if d2 else None,
        error_median_m=median(errors),
        error_over_bound_median=median([e / b for e, b in pairs]) if pairs else None,
        bound_median_m=median(bounds) if bounds else None,
        confidence_median=median(claims) if claims else None,
    )


def _share(count: int, total: int) -> float:
    return count / total if total else math.nan


def outcome_row(o: ChannelOutcome) -> dict[str, Any]:
    """One run for the JSON file."""
    t = o.task
    return {
        "strategy": t.strategy,
        "channel": t.channel,
        "m": t.m,
        "seed": t.seed,
        "duration_s": t.duration_s,
        "in_view": o.in_view,
        "footprint_ratio": o.footprint_ratio,
        "ratio": o.ratio,
        "converged": o.converged,
        "time_to_converge_s": o.time_to_converge_s,
        "time_to_coverage_s": o.time_to_coverage_s,
        "time_within_s": {f"{k:g}": v for k, v in zip(WITHIN, o.time_within_s, strict=True)},
        "lower_bound_s": o.lower_bound_s,
        "errors_m": o.errors_m,
        "mahalanobis2": o.mahalanobis2,
        "bounds_m": o.bounds_m,
        "footprint_bound": o.footprint_bound,
        "confidence": o.confidence,
    }
