"""``experiment channel``: its Cramér–Rao bound against a direct computation, the claimed
region test, the configurations, and a quick run's report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from drone.strategies.coverage import K95
from groundstation.cli import main
from groundstation.experiments import crb
from groundstation.experiments.channel_runs import (
    CHANNELS,
    ChannelTask,
    _mahalanobis2,
    channel_config,
    channel_scenario,
    run_channel,
)
from shared.geometry import smallest_enclosing_circle

pytestmark = pytest.mark.pure


def _circle(n: int, radius: float = 4.0, z: float = 5.0) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)])


def _direct_bound(
    pos: np.ndarray, target: tuple[float, float], eps: float, cov: np.ndarray, priors: list[float]
) -> float:
    """Finite-difference Jacobian of h = p_t + b − 10(ε+e)log10 D, then the Fisher bound."""

    def h(theta: np.ndarray) -> np.ndarray:
        sx, sy, b, e = theta
        d = np.sqrt((pos[:, 0] - sx) ** 2 + (pos[:, 1] - sy) ** 2 + pos[:, 2] ** 2)
        return b - 10.0 * (eps + e) * np.log10(d)

    theta = np.array([target[0], target[1], 0.0, 0.0])
    jac = np.column_stack([(h(theta + dv) - h(theta - dv)) / 2e-6 for dv in np.eye(4) * 1e-6])[
        :, : 2 + len(priors)
    ]
    fisher = jac.T @ np.linalg.solve(cov, jac)
    fisher[2:, 2:] += np.diag(priors)
    inv = np.linalg.inv(fisher)
    return float(math.sqrt(inv[0, 0] + inv[1, 1]))


def test_the_bound_is_the_fisher_bound_of_the_model() -> None:
    pos = _circle(40) + np.array([1.0, 0.5, 0.0])
    target = (0.3, -0.2)
    pos[::2, 2] += 1.0  # the field is over 3D positions: altitude decorrelates too
    gap = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    cov = 9.0 * np.exp(-gap / 5.0) + np.eye(40) * 2.0
    got = crb.position_bound(
        pos, np.ones(40), target, 2.1, sigma_db=3.0, decorrelation_m=5.0, noise_var_db2=2.0,
        tx_spread_db=3.0, exponent_spread=0.3,
    )  # fmt: skip
    assert got == pytest.approx(_direct_bound(pos, target, 2.1, cov, [3 / 9, 3 / 0.09]), rel=1e-4)
    iid = crb.position_bound(
        pos, np.ones(40), target, 2.1, sigma_db=3.0, decorrelation_m=0.0, noise_var_db2=2.0,
        tx_spread_db=0.0, exponent_spread=0.0,
    )  # fmt: skip
    assert iid == pytest.approx(_direct_bound(pos, target, 2.1, np.eye(40) * 11.0, []), rel=1e-4)
    # Correlated shadowing carries less information than as many independent readings.
    assert got > iid


def test_readings_a_metre_apart_under_correlation_are_nearly_one_reading() -> None:
    kwargs = dict(
        sigma_db=3.0, decorrelation_m=5.0, noise_var_db2=0.0, tx_spread_db=0.0,
        exponent_spread=0.0,
    )  # fmt: skip
    few = crb.position_bound(_circle(8), np.ones(8), (0.0, 0.0), 2.0, **kwargs)  # type: ignore[arg-type]
    many = crb.position_bound(_circle(64), np.ones(64), (0.0, 0.0), 2.0, **kwargs)  # type: ignore[arg-type]
    assert many == pytest.approx(few, rel=0.35)
    assert many < few


def test_binning_by_path_length_averages_the_readings_of_a_place() -> None:
    pos = np.array([[0.0, 0, 5], [0.1, 0, 5], [0.1, 0, 5], [1.0, 0, 5], [1.1, 0, 5]])
    mean, rssi, counts = crb.bin_path(pos, np.array([-60.0, -62.0, -61.0, -70.0, -71.0]))
    assert counts.tolist() == [3.0, 2.0]
    assert rssi.tolist() == [-61.0, -70.5]
    assert mean[0].tolist() == pytest.approx([0.2 / 3, 0.0, 5.0])


def test_the_footprint_at_the_bound_is_the_least_disc_holding_every_region() -> None:
    pair = np.array([[0.0, 0.0], [2.0, 0.0]])  # Welzl radius 1 about (1, 0)
    assert crb.footprint_bound(pair, [0.0, 0.0]) == pytest.approx(1.0)
    # A region of radius 1 about the first target: over (1, 0) the footprint needs 2, but
    # over (0.5, 0) it needs 1.5 (the least disc holding the region and the other target).
    one = math.sqrt(2.0) / K95
    assert crb.footprint_bound(pair, [one, 0.0]) == pytest.approx(1.5, abs=1e-6)
    # Equal regions add their radius to the circle's.
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    assert crb.footprint_bound(square, [one] * 4) == pytest.approx(1.0 + 1.0 / math.sqrt(2.0))
    assert crb.footprint_bound(pair, [math.inf, 0.0]) == math.inf
    # Against a search of the centres on a fine grid, for a group whose regions differ.
    rng = np.random.default_rng(3)
    group = rng.uniform(0.0, 10.0, (12, 2))
    bounds = rng.uniform(0.2, 3.0, 12)
    circle = smallest_enclosing_circle(group)
    xs, ys = np.meshgrid(np.linspace(-5.0, 15.0, 801), np.linspace(-5.0, 15.0, 801))
    reach = K95 * bounds / math.sqrt(2.0)
    need = np.max(np.hypot(xs[..., None] - group[:, 0], ys[..., None] - group[:, 1]) + reach, 2)
    assert crb.footprint_bound(group, bounds) == pytest.approx(need.min() / circle.r, abs=5e-3)
    assert crb.footprint_bound(group, bounds) <= need.min() / circle.r + 1e-9
    assert math.isnan(crb.footprint_bound(np.array([[3.0, 3.0]]), [0.0]))


def test_rician_variance_matches_a_monte_carlo_draw() -> None:
    rng = np.random.default_rng(3)
    k = 10**0.6
    h = math.sqrt(k / (k + 1)) + (
        rng.standard_normal(400_000) + 1j * rng.standard_normal(400_000)
    ) * math.sqrt(0.5 / (k + 1))
    assert crb.rician_db_variance(6.0) == pytest.approx(
        float(np.var(10 * np.log10(abs(h) ** 2))), rel=0.02
    )
    assert crb.rician_db_variance(math.inf) == 0.0


def test_mahalanobis_and_the_configurations() -> None:
    assert _mahalanobis2(1.0, 2.0, (1.0, 0.0, 4.0)) == pytest.approx(2.0)
    assert _mahalanobis2(1.0, 0.0, (1.0, 1.0, 1.0)) == math.inf  # singular: never inside
    hard = channel_config("hard")
    assert (hard.shadowing_sigma_db, hard.shadowing_decorrelation_m, hard.tx_offset_db) == (
        6.0, 10.0, 4.0,
    )  # fmt: skip
    assert hard.fading_k_db == 6.0 and hard.loss_rate == 0.1  # the rest of the field preset
    for name in CHANNELS:
        radio = channel_scenario(ChannelTask("pursuit", 10, 1, name)).radio
        assert radio == channel_config(name)


def test_a_run_is_judged_from_truth_and_is_deterministic() -> None:
    task = ChannelTask("pursuit", 10, 2, "field", 40.0, crb=True)
    first = run_channel(task)
    assert first == run_channel(task)
    assert len(first.errors_m) == len(first.bounds_m) == 10
    assert all(b > 0 for b in first.bounds_m)
    assert all(d is None or d >= 0.0 for d in first.mahalanobis2)
    # Errors are distances to the truth where an estimate exists.
    assert all(math.isnan(e) or e >= 0.0 for e in first.errors_m)
    assert first.ratio >= 1.0 and first.footprint_ratio > 0.0
    assert math.isfinite(first.footprint_bound) and first.footprint_bound > 1.0


def test_quick_channel_report(tmp_path: Path) -> None:
    assert main(["experiment", "channel", "--out", str(tmp_path), "--quick", "--workers", "1"]) == 0
    text = (tmp_path / "channel.md").read_text(encoding="utf-8")
    assert "### Against the field-radio targets" in text
    assert "claimed 95 % region holds the truth" in text
    data = json.loads((tmp_path / "channel.json").read_text(encoding="utf-8"))
    section = data["sections"]["channel"]
    runs = section["runs"]
    assert {r["channel"] for r in runs} == {"paper σ 2 dB", "field"}
    assert {r["strategy"] for r in runs} == {"paper", "pursuit"}
    field = [r for r in runs if r["channel"] == "field"]
    assert all(len(r["bounds_m"]) == r["m"] for r in field)
    assert all(r["footprint_bound"] > 1.0 for r in field)
    summary = section["summary"]["pursuit"]["field"]["all"]
    assert summary["runs"] == 1
    assert 0.0 <= summary["in_view_share"] <= 1.0
