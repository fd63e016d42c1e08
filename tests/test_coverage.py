"""Coverage from truth: every target in the footprint from when to the end (hand-made
trajectories), the ``within`` bound on the footprint, and ``simulate``'s result fields."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.recording.readback import read_mission
from groundstation.simulate import simulate
from shared.coverage import held_from, in_view, time_to_coverage, welzl_radii
from shared.result import ResultError, mission_result
from shared.scenario import load_scenario
from tests.synthetic import MISSION, NS, straight, write_mission

pytestmark = pytest.mark.pure

FOV = math.pi / 2  # footprint radius = z
TARGETS = np.array([(-1.0, 0.0), (1.0, 0.0)])  # Welzl radius 1 around the origin


def _track(zs: list[float], xs: list[float] | None = None) -> tuple[np.ndarray, ...]:
    n = len(zs)
    times = np.arange(n, dtype=float)
    xyz = np.column_stack([xs if xs is not None else np.zeros(n), np.zeros(n), zs])
    return times, xyz, np.repeat(TARGETS[None], n, axis=0)


def test_climbing_over_the_centre_covers_from_the_first_step_at_altitude() -> None:
    times, xyz, targets = _track([0.0, 0.5, 0.99, 1.0, 1.5, 1.5])
    assert time_to_coverage(times, xyz, targets, FOV) == 3.0


def test_a_target_leaving_the_footprint_at_the_end_gives_none() -> None:
    times, xyz, targets = _track([2.0, 2.0, 2.0, 2.0], xs=[0.0, 0.0, 0.0, 1.5])
    assert time_to_coverage(times, xyz, targets, FOV) is None


def test_leaving_and_coming_back_restarts_the_clock() -> None:
    times, xyz, targets = _track([2.0] * 6, xs=[0.0, 0.0, 1.5, 0.0, 0.0, 0.0])
    assert list(in_view(xyz, targets, FOV)) == [True, True, False, True, True, True]
    assert time_to_coverage(times, xyz, targets, FOV) == 3.0


def test_within_asks_for_a_footprint_no_larger_than_k_welzl_radii() -> None:
    # Covered from t = 1, but the footprint (z) is 3 radii until it descends to 1.9, then 1.1.
    times, xyz, targets = _track([0.5, 3.0, 3.0, 1.9, 1.1, 1.1])
    assert time_to_coverage(times, xyz, targets, FOV) == 1.0
    assert time_to_coverage(times, xyz, targets, FOV, within=2.0) == 3.0
    assert time_to_coverage(times, xyz, targets, FOV, within=1.2) == 4.0
    assert time_to_coverage(times, xyz, targets, FOV, within=1.05) is None


def test_moving_targets_and_unknown_ones() -> None:
    times, xyz, targets = _track([2.0, 2.0, 2.0, 2.0])
    targets = targets.copy()
    targets[1:, 1, 0] = [1.5, 2.5, 1.5]  # one target drifts out at t = 2, back at t = 3
    assert time_to_coverage(times, xyz, targets, FOV) == 3.0
    assert welzl_radii(targets)[2] == pytest.approx(1.75)
    targets[3, 0] = np.nan  # not known: not in view
    assert time_to_coverage(times, xyz, targets, FOV) is None
    assert held_from(np.array([]), np.array([], dtype=bool)) is None


def test_the_result_carries_the_new_fields_and_checks_them() -> None:
    kwargs = dict(
        converged=True, time_to_converge_s=10.0, final_time_s=12.0,
        final_position=(0.0, 0.0, 3.0), final_targets=[(-1.0, 0.0), (1.0, 0.0)],
        camera_fov_rad=FOV, strategy="pursuit",
    )  # fmt: skip
    r = mission_result(**kwargs, time_to_coverage_s=4.5, confidence=0.97)  # type: ignore[arg-type]
    assert (r.time_to_coverage_s, r.footprint_ratio, r.confidence) == (4.5, 3.0, 0.97)
    with pytest.raises(ResultError, match=r"confidence = 1\.5: must be in \[0, 1\]"):
        mission_result(**kwargs, confidence=1.5)  # type: ignore[arg-type]
    with pytest.raises(ResultError, match="time_to_coverage_s"):
        mission_result(**kwargs, time_to_coverage_s=-1.0)  # type: ignore[arg-type]


def test_simulate_judges_coverage_from_its_own_true_trajectory() -> None:
    run = simulate(load_scenario("scenarios/fig5.toml"))
    r = run.result
    assert r.covered and r.time_to_coverage_s is not None
    # Recomputed from the run's rows: the first step from which every target stays in view.
    flags = in_view(run.poses[:, :3], run.targets, FOV)  # fig5.toml: φ = π/2
    first = int(np.flatnonzero(~flags)[-1]) + 1
    assert r.time_to_coverage_s == pytest.approx(run.times[first])
    assert 0.0 < r.time_to_coverage_s <= r.final_time_s
    assert r.footprint_ratio == pytest.approx(r.footprint_radius_m / r.optimal_radius_m, rel=1e-6)
    assert len(run.confidence) == len(run.times)
    last = run.confidence[-1]
    assert (r.confidence is None) == bool(np.isnan(last))
    assert run.readings is None
    recorded = simulate(load_scenario("scenarios/fig5.toml"), record_readings=True)
    assert recorded.result == r
    assert recorded.readings is not None and recorded.readings.shape[1] == 6
    assert set(np.unique(recorded.readings[:, 1]).astype(int)) == set(range(10))


def test_the_recorded_mission_is_judged_from_its_truth(tmp_path: Path) -> None:
    """The launcher's result from an MCAP file: tests/synthetic.py's mission has every
    target in the 5 m footprint from t = 4 s on (the drone at y = -4 flying north)."""
    path = write_mission(tmp_path / "syn.mcap")
    result, _info = read_mission(
        path, MISSION, "d1", duration_s=20.0, period_s=0.1, camera_fov_rad=FOV, strategy="pursuit"
    )
    assert result is not None and result.converged
    assert result.time_to_coverage_s == pytest.approx(4.0, abs=0.1)
    assert result.footprint_ratio == pytest.approx(5.0 / 2.0)
    assert result.confidence is None  # its states claim none


def test_view_figures_count_from_the_first_full_view() -> None:
    from shared.coverage import view_figures

    # two targets 2 m apart (Welzl radius 1 m); footprint radius = z (φ = 90°)
    targets = np.array([[[-1.0, 0.0], [1.0, 0.0]]] * 4)
    drone = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1.0], [0.0, 0.0, 0.5], [0.0, 0.0, 3.0]])
    share, mean, top = view_figures(drone, targets, math.pi / 2)
    assert share == pytest.approx(2 / 3)  # in view at steps 1 and 3 of steps 1-3
    assert mean == pytest.approx((1.0 + 0.5 + 3.0) / 3)
    assert top == pytest.approx(3.0)
    never = view_figures(drone[:1], targets[:1], math.pi / 2)
    assert never == (None, None, None)


def test_a_vehicle_landed_a_few_centimetres_below_home_still_has_a_result(
    tmp_path: Path,
) -> None:
    # An autopilot's truth of a landed vehicle reads a few cm below its home: that is the
    # ground (footprint nil), not a result that cannot be made.
    def landed(t_ns: int) -> tuple[float, float, float]:
        x, y, _ = straight(t_ns)
        return (x, y, 5.0 if t_ns < 1 * NS else -0.03)

    path = write_mission(tmp_path / "landed.mcap", flight=landed)
    result, _info = read_mission(
        path, MISSION, "d1", duration_s=20.0, period_s=0.1, camera_fov_rad=FOV, strategy="pursuit"
    )
    assert result is not None
    assert result.final_position[2] == 0.0
    assert not result.covered
