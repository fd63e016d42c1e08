"""``analyze --rerun``: the recorded RSSI and drone poses fed through the *current*
estimator, open loop, and its target estimates compared with the recorded truth.

The drone's own pipeline, step for step as :class:`drone.core.DroneCore` runs it:
each RSSI sample goes into a :class:`drone.ranging.RangeBank` at its stamp, with the
altitude of the last control step (and to the tracker's ``observe``); at each recorded
DroneState (the pose the drone believed, at its stamp) the bank's ranges go into the
tracker that the scenario's strategy chooses (``Strategy.make_tracker()``: the least
squares :class:`drone.localization.Localizer` for the paper's strategy).
The estimates are read at up to ``max_points`` instants and compared with the truth at
the same instant. Open loop: the recorded path is what it is; only the estimator is new.
So a filter can be tuned on a field log, and the recorded estimates are the baseline.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from drone.ranging import RangeBank, RangeFilterConfig
from drone.strategies import make_strategy
from drone.strategies.base import Locator
from drone.vehicle import Pose
from groundstation.analysis.load import MissionData
from groundstation.analysis.metrics import estimate_errors, evenly_spaced, sample_at
from shared.radio import RadioModel
from shared.scenario import Scenario


@dataclass(frozen=True)
class RerunResult:
    t: np.ndarray
    """(k,) instants at which the estimates were compared with the truth."""
    mean_error: np.ndarray
    """(k,) mean position error over the beacons placed (NaN when none)."""
    placed_share: np.ndarray
    """(k,) share of the beacons heard that had an estimate."""
    final_errors: dict[str, float | None]
    recorded_t: np.ndarray
    recorded_error: np.ndarray
    """The same measure for the estimates recorded in the file (the baseline)."""
    dropped: dict[str, int]

    def summary(self) -> dict[str, Any]:
        def stat(v: np.ndarray) -> dict[str, float] | None:
            v = v[np.isfinite(v)]
            if len(v) == 0:
                return None
            return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}

        final = [e for e in self.final_errors.values() if e is not None]
        return {
            "instants": len(self.t),
            "mean_error_m": stat(self.mean_error),
            "final_mean_error_m": float(np.mean(final)) if final else None,
            "final_placed": len(final),
            "final_errors_m": self.final_errors,
            "recorded_mean_error_m": stat(self.recorded_error),
            "recorded_final_mean_error_m": (
                float(self.recorded_error[-1])
                if len(self.recorded_error) and np.isfinite(self.recorded_error[-1])
                else None
            ),
            "dropped": self.dropped,
        }


def rerun(
    data: MissionData,
    scenario: Scenario,
    *,
    strategy: str | None = None,
    max_points: int = 500,
    progress: Callable[[int], None] | None = None,
) -> RerunResult:
    """Run the estimator over ``data`` (see the module doc); ``strategy`` overrides the
    scenario's (it chooses the tracker)."""
    bank = RangeBank(
        RadioModel.from_config(scenario.radio),
        RangeFilterConfig.for_drone(scenario.drone),
        scenario.drone.max_beacons,
    )
    key = "strategy" if strategy is not None else "[drone] strategy"
    tracker = make_strategy(strategy or scenario.drone.strategy, scenario, key).make_tracker()
    ids = sorted(b for b, s in data.beacons.items() if len(s.rssi_t))
    ev_t, ev_b, ev_v = _readings(data, ids)
    st, sx, sy, sz, sh = _states(data)
    evaluate = set(evenly_spaced(len(st), max_points).tolist())
    truth = _truth_lookup(data, ids)
    altitude = scenario.drone.altitude_m
    dropped: dict[str, int] = {}
    j = 0
    out: list[tuple[float, float, float]] = []  # t, mean error, share placed
    final: dict[str, float | None] = {}
    for k in range(len(st)):
        t = float(st[k])
        while j < len(ev_t) and ev_t[j] <= t:
            beacon, rssi, t_e = ids[ev_b[j]], float(ev_v[j]), float(ev_t[j])
            reason = bank.observe(beacon, rssi, t_e, altitude)
            if reason is not None:
                dropped[reason] = dropped.get(reason, 0) + 1
            else:
                tracker.observe(beacon, rssi, t_e)
            j += 1
        altitude = float(sz[k])
        ranges = bank.ranges(t)
        tracker.add(Pose(float(sx[k]), float(sy[k]), altitude, float(sh[k])), ranges, t)
        if progress is not None and k % 256 == 0:
            progress(256)
        if k not in evaluate:
            continue
        errors = _errors(tracker, ranges.keys(), truth, t)
        placed = [e for e in errors.values() if e is not None]
        mean = float(np.mean(placed)) if placed else np.nan
        out.append((t, mean, len(placed) / len(ranges) if ranges else 0.0))
        final = errors
    recorded_t, recorded_error = estimate_errors(data, max_points=max_points)
    table = np.asarray(out, dtype=np.float64).reshape(-1, 3)
    return RerunResult(
        t=table[:, 0],
        mean_error=table[:, 1],
        placed_share=table[:, 2],
        final_errors=final,
        recorded_t=recorded_t,
        recorded_error=recorded_error,
        dropped=dropped,
    )


def _readings(data: MissionData, ids: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every RSSI reading of ``ids`` in time order: times, beacon indices, dBm."""
    if not ids:
        return np.empty(0), np.empty(0, dtype=np.int64), np.empty(0)
    ev_t = np.concatenate([np.asarray(data.beacons[b].rssi_t) for b in ids])
    ev_b = np.concatenate(
        [np.full(len(data.beacons[b].rssi_t), i, dtype=np.int64) for i, b in enumerate(ids)]
    )
    ev_v = np.concatenate([np.asarray(data.beacons[b].rssi_dbm) for b in ids])
    order = np.argsort(ev_t, kind="stable")
    return ev_t[order], ev_b[order], ev_v[order]


def _states(data: MissionData) -> tuple[np.ndarray, ...]:
    """The drone's states in time order: t, x, y, z, heading."""
    st = np.asarray(data.state_t)
    order = np.argsort(st, kind="stable")
    rest = (data.state_x, data.state_y, data.state_z, data.state_heading)
    return (st[order], *(np.asarray(a)[order] for a in rest))


Lookup = dict[str, tuple[np.ndarray, np.ndarray]]


def _truth_lookup(data: MissionData, ids: list[str]) -> Lookup:
    return {b: data.beacons[b].sorted_truth() for b in ids if len(data.beacons[b].truth_t)}


def _errors(locator: Locator, beacons: Any, truth: Lookup, t: float) -> dict[str, float | None]:
    errors: dict[str, float | None] = {}
    at = np.array([t])
    for b in beacons:
        estimate = locator.estimate(b)
        if estimate is None or b not in truth:
            errors[b] = None
            continue
        bt, bxy = truth[b]
        true_xy = sample_at(bt, bxy, at)[0]
        e = float(np.hypot(estimate[0] - true_xy[0], estimate[1] - true_xy[1]))
        errors[b] = e if np.isfinite(e) else None
    return errors
