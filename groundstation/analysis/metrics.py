"""The numbers of a mission, from its recording (pure: arrays in, numbers out).

Geometry is judged against the truth (simulation, or a field log with surveyed
positions): at each instant of a :class:`Timeline` (the drone's poses, at most
``max_points`` of them evenly spread) the true targets are where their last truth
sample put them, the optimum is Welzl's smallest enclosing circle of them, and

- ``max_distance``: the largest 2D distance from the drone to a target;
- ``ratio``: ``max_distance / optimal radius`` (1 is the best any position can do);
- ``covered``: every target inside the camera footprint of radius ``z·tan(φ/2)``.

The mission spans from its *start* (the drone's first state out of IDLE, wherever it
comes in the recording) to its *end* (the first state with the goal reached; else the
last state within ``duration_s`` of the start; else the last state), as
:mod:`groundstation.recording.span` defines it for ``run`` too: every time reported,
and every plot's time axis, is seconds from the start; only the span is judged (RSSI
counts and delays included: a recording may begin long before the start and goes on a
little after the end while the launcher stops its processes).

Shares of time weight each instant by the time to the next one. "After convergence"
means after ``time_to_converge_s`` (the drone stopped over its centre: mode ASCENDING
or HOVERING on the way to a reached goal), or for a group that never lets it stop (a
mobile group) after ``time_within_10pct_s`` (from then on the ratio stays ≤ 1.1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.analysis.load import (
    MissionData,
    mission_metadata,
    recorded_overrides,
    recorder_drops,
)
from groundstation.recording.span import mission_span as recorded_span
from groundstation.recording.span import second_writer
from shared.coverage import time_to_coverage
from shared.geometry import smallest_enclosing_circle
from shared.scenario import MissionConfig

WITHIN = 1.1
"""``time_within_10pct_s``: the ratio stays at or below this from then on."""


@dataclass(frozen=True)
class Span:
    """The mission within the recording (:mod:`groundstation.recording.span`), in seconds
    of mission time as recorded."""

    start: float
    end: float
    goal: bool
    stop: float | None = None
    """When the drone stopped over its centre (ASCENDING or HOVERING), if it did."""
    second_writer: str | None = None
    """Why the states on the drone's key are not all the drone's (then no goal)."""

    def mask(self, t: np.ndarray) -> np.ndarray:
        eps = 1e-9
        result: np.ndarray = (t >= self.start - eps) & (t <= self.end + eps)
        return result


def mission_span(data: MissionData) -> Span | None:
    """Start and end of the mission (see the module doc); None without drone data."""
    if len(data.state_ns) == 0:
        track_t, _ = data.drone_track()
        if len(track_t) == 0:
            return None
        return Span(float(track_t[0]), float(track_t[-1]), False)
    duration = data.scenario.mission.duration_s if data.scenario is not None else None
    goals = [g == 1 for g in data.state_goal]
    span = recorded_span(data.state_ns, data.state_mode, goals, duration)
    assert span is not None
    stop = None if span.stop_ns is None else span.stop_ns / 1e9
    period_s = data.scenario.mission.dt_s if data.scenario is not None else MissionConfig().dt_s
    why = second_writer(data.state_ids, round(period_s * 1e9))
    return Span(span.start_ns / 1e9, span.end_ns / 1e9, span.goal and why is None, stop, why)


@dataclass(frozen=True)
class Timeline:
    t: np.ndarray
    """(n,) seconds from the mission's start."""
    drone: np.ndarray
    """(n, 3) the drone's position."""
    targets: np.ndarray
    """(n, m, 2) true target positions (NaN before a target's first truth)."""
    ids: tuple[str, ...]
    optimal: np.ndarray
    """(n, 3) Welzl circle (cx, cy, r) of the known targets; NaN when none."""
    max_distance: np.ndarray
    footprint: np.ndarray
    ratio: np.ndarray
    covered: np.ndarray
    weights: np.ndarray
    """(n,) seconds each instant stands for."""


def evenly_spaced(n: int, max_points: int) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    idx = np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
    return idx


def sample_at(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values`` of the last sample at or before each of ``at`` (NaN before the first)."""
    idx = np.searchsorted(times, at, side="right") - 1
    out = np.full((len(at), *values.shape[1:]), np.nan)
    ok = idx >= 0
    out[ok] = values[idx[ok]]
    return out


def build_timeline(data: MissionData, span: Span | None, max_points: int = 1000) -> Timeline | None:
    """The geometry over the span, or None without drone poses or target truth."""
    t_all, xyz_all = data.drone_track()
    if span is None or len(t_all) == 0 or not data.has_truth():
        return None
    inside = span.mask(t_all)
    if not inside.any():
        return None
    t_all, xyz_all = t_all[inside], xyz_all[inside]
    keep = evenly_spaced(len(t_all), max_points)
    t_rec, drone = t_all[keep], xyz_all[keep]
    t = t_rec - span.start
    ids = tuple(sorted(b for b, s in data.beacons.items() if len(s.truth_t)))
    targets = np.full((len(t), len(ids), 2), np.nan)
    for j, ident in enumerate(ids):
        targets[:, j, :] = sample_at(*data.beacons[ident].sorted_truth(), t_rec)
    optimal = np.full((len(t), 3), np.nan)
    last_key: bytes | None = None
    last_circle = (np.nan, np.nan, np.nan)
    for i in range(len(t)):
        known = targets[i][~np.isnan(targets[i, :, 0])]
        if len(known) == 0:
            continue
        key = known.tobytes()
        if key != last_key:
            c = smallest_enclosing_circle(known)
            last_circle, last_key = (c.x, c.y, c.r), key
        optimal[i] = last_circle
    dx = targets[:, :, 0] - drone[:, None, 0]
    dy = targets[:, :, 1] - drone[:, None, 1]
    dist = np.hypot(dx, dy)
    max_distance = np.where(np.isnan(dist), -np.inf, dist).max(axis=1)
    max_distance[np.isinf(max_distance)] = np.nan
    with np.errstate(invalid="ignore"):
        footprint = np.maximum(drone[:, 2], 0.0) * math.tan(0.5 * data.camera_fov_rad)
        r = optimal[:, 2]
        ratio = np.where(r > 0, max_distance / np.where(r > 0, r, 1.0), np.nan)
        covered = max_distance <= footprint * (1 + 1e-9)
    weights = np.diff(t, append=t[-1]) if len(t) > 1 else np.ones(1)
    return Timeline(
        t, drone, targets, ids, optimal, max_distance, footprint, ratio, covered, weights
    )


def _stats(values: Sequence[float] | np.ndarray) -> dict[str, float | None] | None:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return None
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
        "min": float(v.min()),
    }


def convergence(span: Span | None) -> tuple[bool, float | None]:
    """(goal reached, seconds from the start until the drone stopped over its centre)."""
    if span is None or not span.goal:
        return False, None
    return True, None if span.stop is None else span.stop - span.start


def time_within(tl: Timeline, bound: float = WITHIN) -> float | None:
    """First time from which the ratio stays at or below ``bound`` to the end."""
    ok = np.isfinite(tl.ratio) & (tl.ratio <= bound)
    if not ok.any() or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    first = 0 if len(bad) == 0 else bad[-1] + 1
    return float(tl.t[first])


def beacon_stats(data: MissionData, span: Span | None = None) -> dict[str, Any]:
    """Per-beacon rate and loss (from seq gaps) of the samples stamped within the span,
    and the totals."""
    per: dict[str, dict[str, Any]] = {}
    for ident in sorted(data.beacons):
        s = data.beacons[ident]
        t = np.asarray(s.rssi_t)
        inside = span.mask(t) if span is not None else np.ones(len(t), dtype=bool)
        if not inside.any():
            continue
        seq = np.asarray(s.seq)[inside]
        t = t[inside]
        unique = np.unique(seq)
        expected = int(unique[-1] - unique[0] + 1)
        heard_s = float(t.max() - t.min()) if len(t) > 1 else 0.0
        per[ident] = {
            "received": len(seq),
            "expected": expected,
            "lost": expected - len(unique),
            "duplicates": len(seq) - len(unique),
            "rate_hz": (len(unique) - 1) / heard_s if heard_s > 0 else None,
        }
    received = sum(p["received"] for p in per.values())
    expected = sum(p["expected"] for p in per.values())
    lost = sum(p["lost"] for p in per.values())
    rates = [p["rate_hz"] for p in per.values() if p["rate_hz"] is not None]
    return {
        "count": len(per),
        "received": received,
        "expected": expected,
        "lost": lost,
        "loss_share": lost / expected if expected else None,
        "duplicates": sum(p["duplicates"] for p in per.values()),
        "rate_hz_median": float(np.median(rates)) if rates else None,
        "per_beacon": per,
    }


def delivery_delay_ms(data: MissionData, span: Span | None = None) -> dict[str, Any] | None:
    """Delivery delay (recorder's log time − publish time) of the RSSI samples stamped
    within the span."""
    delays = [
        np.asarray(s.delay_ns)[span.mask(np.asarray(s.rssi_t))]
        if span is not None
        else np.asarray(s.delay_ns)
        for s in data.beacons.values()
        if len(s.delay_ns)
    ]
    delays = [d for d in delays if len(d)]
    if not delays:
        return None
    d = np.concatenate(delays) / 1e6
    return {
        "count": len(d),
        "median": float(np.median(d)),
        "p95": float(np.percentile(d, 95)),
        "p99": float(np.percentile(d, 99)),
        "max": float(d.max()),
        "min": float(d.min()),
    }


def estimate_errors(
    data: MissionData, span: Span | None = None, max_points: int = 1000
) -> tuple[np.ndarray, np.ndarray]:
    """(t, mean error of the drone's position estimates over the beacons it placed);
    with a span: only within it, and t in seconds from its start."""
    if not len(data.est_t) or not data.has_truth():
        return np.empty(0), np.empty(0)
    t_all = np.unique(np.asarray(data.est_t))
    if span is not None:
        t_all = t_all[span.mask(t_all)]
    t = t_all[evenly_spaced(len(t_all), max_points)]
    total = np.zeros(len(t))
    count = np.zeros(len(t))
    for s in data.beacons.values():
        if not len(s.est_t) or not len(s.truth_t):
            continue
        et = np.asarray(s.est_t)
        est = np.column_stack([np.asarray(s.est_x), np.asarray(s.est_y)])
        order = np.argsort(et, kind="stable")
        at = sample_at(et[order], est[order], t)
        truth = sample_at(*s.sorted_truth(), t)
        err = np.hypot(at[:, 0] - truth[:, 0], at[:, 1] - truth[:, 1])
        ok = np.isfinite(err)
        total[ok] += err[ok]
        count[ok] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return (t - span.start if span is not None else t), mean


def after(t: np.ndarray, values: np.ndarray, start: float | None) -> np.ndarray:
    if start is None:
        return np.empty(0)
    return values[t >= start]


def compute_metrics(data: MissionData, span: Span | None, tl: Timeline | None) -> dict[str, Any]:
    """Every metric of the mission as plain JSON values (see the module doc)."""
    converged, t_conv = convergence(span)
    meta, overrides = mission_metadata(data), recorded_overrides(data.metadata)
    result: dict[str, Any] = {
        "file": str(data.path),
        "mission": data.mission,
        "scenario": meta.get("scenario_name") or meta.get("scenario") or None,
        "scenario_source": data.scenario_note,
        "strategy": overrides.get("strategy")
        or (data.scenario.drone.strategy if data.scenario else None),
        "overrides": overrides,
        "software_version": meta.get("software_version"),
        "messages": data.messages,
        "start_s": None if span is None else span.start,
        "duration_s": None if span is None else span.end - span.start,
        "converged": converged,
        "second_writer": None if span is None else span.second_writer,
        "time_to_converge_s": t_conv,
        "time_within_10pct_s": None,
        "time_to_coverage_s": None,
        "confidence": _last_confidence(data, span),
        "final": None,
        "ratio": None,
        "coverage_share": None,
        "tracking_error_m": None,
        "estimate_error_m": None,
        "beacons": beacon_stats(data, span),
        "delivery_delay_ms": delivery_delay_ms(data, span),
        "recorder_dropped": recorder_drops(data),
        "bad_payloads": dict(data.bad_payloads),
        "skipped_topics": data.skipped,
        "truth": tl is not None,
    }
    if tl is not None:
        result.update(_truth_metrics(data, span, tl, t_conv))
    return result


def _truth_metrics(
    data: MissionData, span: Span | None, tl: Timeline, t_conv: float | None
) -> dict[str, Any]:
    """The metrics that need the truth (``tl``), counted from convergence when it came,
    else from the first time within 10 %."""
    within = time_within(tl)
    settle = t_conv if t_conv is not None else within
    finite = np.isfinite(tl.ratio)
    w = tl.weights
    centre_error = np.hypot(tl.drone[:, 0] - tl.optimal[:, 0], tl.drone[:, 1] - tl.optimal[:, 1])
    out: dict[str, Any] = {
        "time_within_10pct_s": within,
        # the timeline counts from the start already
        "time_to_coverage_s": time_to_coverage(tl.t, tl.drone, tl.targets, data.camera_fov_rad),
        "final": final_state(tl),
        "ratio": {
            "final": _num(tl.ratio[-1]),
            "min": _num(tl.ratio[finite].min()) if finite.any() else None,
            "after_convergence": _stats(after(tl.t, tl.ratio, settle)),
        },
        "coverage_share": (
            float((w * tl.covered).sum() / w.sum()) if w.sum() > 0 else (float(tl.covered[-1]))
        ),
        "tracking_error_m": _stats(after(tl.t, centre_error, settle)),
    }
    et, err = estimate_errors(data, span)
    if len(et):
        out["estimate_error_m"] = {
            "after_convergence": _stats(after(et, err, settle)),
            "overall": _stats(err),
            "final": _num(err[-1]),
        }
    return out


def final_state(tl: Timeline) -> dict[str, Any]:
    """The geometry at the mission's end (the timeline's last instant)."""
    last = len(tl.t) - 1
    final_targets = tl.targets[last][~np.isnan(tl.targets[last, :, 0])]
    return {
        "time_s": float(tl.t[last]),
        "position": [float(v) for v in tl.drone[last]],
        "radius_m": _num(tl.max_distance[last]),
        "optimal_center": [_num(tl.optimal[last, 0]), _num(tl.optimal[last, 1])],
        "optimal_radius_m": _num(tl.optimal[last, 2]),
        "ratio": _num(tl.ratio[last]),
        "covered": bool(tl.covered[last]),
        "footprint_radius_m": _num(tl.footprint[last]),
        "targets": [[float(x), float(y)] for x, y in final_targets],
    }


def _last_confidence(data: MissionData, span: Span | None) -> float | None:
    """The drone's claimed confidence in its last state of the span (None: not claimed)."""
    t = np.asarray(data.state_t)
    if span is None or len(t) == 0:
        return None
    inside = np.flatnonzero(span.mask(t))
    if len(inside) == 0:
        return None
    last = inside[np.argmax(t[inside])]
    return _num(data.state_confidence[last])


def _num(value: float) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def series_for_json(tl: Timeline, points: int = 200) -> dict[str, list[float | None]]:
    """A decimated copy of the timeline for the metrics file."""
    idx = evenly_spaced(len(tl.t), points)
    return {
        "t": [float(v) for v in tl.t[idx]],
        "max_distance_m": [_num(v) for v in tl.max_distance[idx]],
        "optimal_radius_m": [_num(v) for v in tl.optimal[idx, 2]],
        "ratio": [_num(v) for v in tl.ratio[idx]],
        "footprint_radius_m": [_num(v) for v in tl.footprint[idx]],
        "z_m": [float(v) for v in tl.drone[idx, 2]],
    }
