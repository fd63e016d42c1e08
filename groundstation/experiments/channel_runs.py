"""The channel sweep's measurement: one static mission on a named channel (pure).

Table 3's setup (targets uniform in [0, 10]², start (0, 0) heading 3π/2, Table 2
parameters, 10 Hz RSSI) on one of :data:`CHANNELS`. Judged from truth at the end: every
target in view, the footprint's and the drone's ratios to the Welzl radius, the time from
which every target stays in view (:func:`shared.coverage.time_to_coverage`, also within a
footprint ≤ k × the Welzl radius), the time to converge over the noise-free lower bound,
each target's final position error and — where the strategy states its covariance — its
squared Mahalanobis distance to the truth, the drone's claimed confidence and, with
``crb``, each target's Cramér–Rao bound for the readings its path collected
(:mod:`groundstation.experiments.crb`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from drone.core import Decision
from groundstation.experiments import crb
from groundstation.experiments.runs import AREA, HEADING_RAD, START, lower_bound_s
from groundstation.simulate import SimulationRun, simulate
from shared.channel import BeaconChannel
from shared.coverage import time_to_coverage
from shared.scenario import RADIO_PRESETS, RadioConfig, Scenario, parse_scenario

CHANNELS: dict[str, dict[str, Any]] = {
    "paper σ 0 dB": {"shadowing_sigma_db": 0.0},
    "paper σ 2 dB": {"shadowing_sigma_db": 2.0},
    "paper σ 4 dB": {"shadowing_sigma_db": 4.0},
    "field": {"preset": "field"},
    "hard": {
        "preset": "field",
        "shadowing_sigma_db": 6.0,
        "shadowing_decorrelation_m": 10.0,
        "tx_offset_db": 4.0,
    },
}
"""The ``[radio]`` table of each configuration (``hard``: the field preset with correlated
shadowing σ 6 dB over 10 m and p_t offsets ±4 dB)."""
WITHIN = (2.0, 1.2)
"""Footprint bounds (× the Welzl radius) of the ``time_within`` figures."""
CHI2_95_2D = 5.991
"""The 95 % quantile of χ² with 2 degrees of freedom: the claimed 95 % region."""


@dataclass(frozen=True)
class ChannelTask:
    strategy: str
    m: int
    seed: int
    channel: str
    duration_s: float = 400.0
    crb: bool = False


def channel_cost(task: ChannelTask) -> float:
    return task.duration_s * (10.0 + task.m) * (2.0 if task.crb else 1.0)


def channel_scenario(task: ChannelTask) -> Scenario:
    data = {
        "mission": {"name": "experiment", "duration_s": task.duration_s, "seed": task.seed},
        "drone": {"start": list(START), "heading_rad": HEADING_RAD, "strategy": task.strategy},
        "radio": {"rate_hz": 10.0, **CHANNELS[task.channel]},
        "targets": {"count": task.m, "area": list(AREA)},
    }
    return parse_scenario(data, f"experiment m={task.m} seed={task.seed} {task.channel}")


@dataclass(frozen=True)
class ChannelOutcome:
    task: ChannelTask
    in_view: bool
    """Every true target in the footprint at the end."""
    footprint_ratio: float
    ratio: float
    converged: bool
    time_to_converge_s: float | None
    time_to_coverage_s: float | None
    time_within_s: tuple[float | None, ...]
    """Per :data:`WITHIN` bound k: every target stays in a footprint ≤ k × r from then on."""
    lower_bound_s: float
    errors_m: tuple[float, ...]
    """Per target: distance of the final estimate to the truth (NaN: no estimate)."""
    mahalanobis2: tuple[float | None, ...]
    """Per target: squared Mahalanobis distance of the truth (None: no covariance claimed)."""
    confidence: float | None
    bounds_m: tuple[float, ...] = ()
    """With ``crb``: per target, the Cramér–Rao bound on the position error (m)."""
    footprint_bound: float = math.nan
    """With ``crb``: the footprint ratio an estimator at those bounds would need
    (:func:`~groundstation.experiments.crb.footprint_bound`); NaN without."""

    def over_bound(self, t: float | None) -> float:
        """``t`` / lower bound; inf for never (so that a median counts the failures)."""
        if self.lower_bound_s <= 0.0:
            return math.nan
        return math.inf if t is None else t / self.lower_bound_s


def run_channel(task: ChannelTask) -> ChannelOutcome:
    scenario = channel_scenario(task)
    run = simulate(scenario, record_readings=task.crb)
    r = run.result
    d = scenario.drone
    xyz = run.poses[:, :3]
    fov = d.camera_fov_rad
    truth = run.targets[-1]
    errors, distances = _judge(run.last_decision, run.beacon_ids, truth)
    bounds = _bounds(run, scenario) if task.crb else ()
    return ChannelOutcome(
        task=task,
        in_view=r.covered,
        footprint_ratio=math.nan if r.footprint_ratio is None else r.footprint_ratio,
        ratio=math.nan if r.ratio is None else r.ratio,
        converged=r.converged,
        time_to_converge_s=r.time_to_converge_s,
        time_to_coverage_s=r.time_to_coverage_s,
        time_within_s=tuple(
            time_to_coverage(run.times, xyz, run.targets, fov, within=k) for k in WITHIN
        ),
        lower_bound_s=lower_bound_s(d.start, d.heading_rad, r.optimal_center, d.v_max, d.u_max),
        errors_m=errors,
        mahalanobis2=distances,
        confidence=r.confidence,
        bounds_m=bounds,
        footprint_bound=crb.footprint_bound(truth, bounds) if task.crb else math.nan,
    )


def _judge(
    decision: Decision | None, ids: tuple[str, ...], truth: np.ndarray
) -> tuple[tuple[float, ...], tuple[float | None, ...]]:
    errors: list[float] = []
    distances: list[float | None] = []
    for ident, (tx, ty) in zip(ids, truth.tolist(), strict=True):
        position = None if decision is None else decision.positions.get(ident)
        belief = None if decision is None else decision.beliefs.get(ident)
        if position is None:
            errors.append(math.nan)
            distances.append(None)
            continue
        ex, ey = tx - position[0], ty - position[1]
        errors.append(math.hypot(ex, ey))
        distances.append(None if belief is None else _mahalanobis2(ex, ey, belief.covariance))
    return tuple(errors), tuple(distances)


def _mahalanobis2(ex: float, ey: float, cov: tuple[float, float, float]) -> float:
    sxx, sxy, syy = cov
    det = sxx * syy - sxy * sxy
    if not (math.isfinite(det) and det > 0.0):
        return math.inf
    return (syy * ex * ex - 2.0 * sxy * ex * ey + sxx * ey * ey) / det


def _bounds(run: SimulationRun, scenario: Scenario) -> tuple[float, ...]:
    radio = scenario.radio
    readings = run.readings if run.readings is not None else np.empty((0, 6))
    noise = crb.rician_db_variance(radio.fading_k_db) + radio.quantization_db**2 / 12.0
    out = []
    for k, (tx, ty) in enumerate(run.targets[-1].tolist()):
        mine = readings[readings[:, 1] == k]
        positions, _, counts = crb.bin_path(mine[:, 2:5], mine[:, 5])
        channel = BeaconChannel(radio, scenario.mission.seed, k)
        out.append(
            crb.position_bound(
                positions,
                counts,
                (tx, ty),
                channel.model.path_loss_exponent,
                sigma_db=radio.shadowing_sigma_db,
                decorrelation_m=radio.shadowing_decorrelation_m,
                noise_var_db2=noise,
                tx_spread_db=radio.tx_offset_db,
                exponent_spread=radio.path_loss_exponent_spread,
            )
        )
    return tuple(out)


def channel_config(name: str) -> RadioConfig:
    """The channel values of configuration ``name`` (for the report)."""
    values = dict(CHANNELS[name])
    preset = values.pop("preset", "paper")
    return RadioConfig(preset=preset, **{**RADIO_PRESETS[preset], **values})
