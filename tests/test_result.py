"""The mission result: derived fields, coverage, deterministic JSON."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.errors import MessageError, RangecoverError
from shared.result import MissionResult, ResultError, mission_result, parse_result, result_json

pytestmark = pytest.mark.pure

SQUARE = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0), (2.0, 1.0)]
FOV = math.pi / 2  # footprint radius = z


def _result(**overrides: Any) -> MissionResult:
    kwargs: dict[str, Any] = {
        "converged": True,
        "time_to_converge_s": 42.5,
        "final_time_s": 120.0,
        "final_position": (2.0, 2.0, 3.0),
        "final_targets": SQUARE,
        "camera_fov_rad": FOV,
        "strategy": "paper",
    }
    kwargs.update(overrides)
    return mission_result(**kwargs)


def test_derived_fields() -> None:
    r = _result()
    assert r.radius_m == pytest.approx(math.sqrt(8))
    assert r.optimal_center == pytest.approx((2.0, 2.0))
    assert r.optimal_radius_m == pytest.approx(math.sqrt(8))
    assert r.ratio == pytest.approx(1.0)
    assert r.footprint_radius_m == pytest.approx(3.0)
    assert r.covered is True  # 3.0 >= 2.83
    assert r.final_targets == tuple(SQUARE)


def test_ratio_and_coverage_off_centre() -> None:
    r = _result(final_position=(1.0, 2.0, 3.0))
    assert r.radius_m == pytest.approx(math.hypot(3.0, 2.0))
    assert r.ratio == pytest.approx(math.hypot(3.0, 2.0) / math.sqrt(8))
    assert r.covered is False  # 3.61 > 3.0
    assert _result(final_position=(1.0, 2.0, 3.7)).covered is True


def test_coverage_boundary_uses_the_half_angle() -> None:
    # φ = 60°: footprint radius z·tan(30°); exactly on the boundary counts as covered.
    z = math.sqrt(8) / math.tan(math.pi / 6)
    assert _result(camera_fov_rad=math.pi / 3, final_position=(2.0, 2.0, z)).covered
    assert not _result(camera_fov_rad=math.pi / 3, final_position=(2.0, 2.0, z * 0.999)).covered


def test_coincident_targets_have_no_ratio() -> None:
    r = _result(final_targets=[(1.0, 1.0), (1.0, 1.0)], final_position=(1.0, 1.0, 2.0))
    assert r.optimal_radius_m == 0.0
    assert r.ratio is None
    assert json.loads(result_json(r))["ratio"] is None


def test_json_has_the_interface_keys_in_a_stable_order() -> None:
    text = result_json(_result(time_to_converge_s=None, converged=False))
    assert "\n" not in text
    data = json.loads(text)
    assert list(data) == [
        "converged",
        "time_to_converge_s",
        "final_time_s",
        "final_position",
        "final_targets",
        "radius_m",
        "optimal_center",
        "optimal_radius_m",
        "ratio",
        "covered",
        "strategy",
        "footprint_radius_m",
        "time_to_coverage_s",
        "footprint_ratio",
        "confidence",
        "in_view_share",
        "footprint_ratio_mean",
        "footprint_ratio_max",
        "stop_to_hover_s",
        "start_to_follow_s",
    ]
    assert data["converged"] is False
    assert data["time_to_converge_s"] is None
    assert data["final_position"] == [2.0, 2.0, 3.0]
    assert data["final_targets"][1] == [4.0, 0.0]
    assert data["strategy"] == "paper"


def test_a_result_without_the_motion_figures_still_reads() -> None:
    data = json.loads(result_json(_result()))
    del data["stop_to_hover_s"], data["start_to_follow_s"]
    back = parse_result(json.dumps(data))
    assert back.stop_to_hover_s is None and back.start_to_follow_s is None
    assert back == _result()


def test_json_round_trips() -> None:
    r = _result()
    assert parse_result(result_json(r)) == r
    with pytest.raises(MessageError, match="MissionResult"):
        parse_result('{"converged": "yes"}')


def test_json_is_byte_deterministic_and_ignores_last_ulp_noise() -> None:
    a = result_json(_result(final_position=(1.1, 2.2, 3.3)))
    assert a == result_json(_result(final_position=(1.1, 2.2, 3.3)))
    # Inputs that differ in the last bits (another summation order, another platform)
    # give the same bytes.
    b = result_json(_result(final_position=(math.nextafter(1.1, 2), 2.2, 3.3)))
    assert a == b
    # A negative zero is written as 0.0.
    c = result_json(_result(final_position=(-0.0, 0.0, 3.0)))
    assert '"final_position":[0.0,0.0,3.0]' in c


def test_rounding_keeps_what_matters() -> None:
    r = _result(final_position=(1.234567891234, 2.0, 3.0))
    assert r.final_position[0] == pytest.approx(1.234567891234, abs=1e-9)
    assert r.final_position[0] != 1.234567891234


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=2, max_size=20, unique=True
    ),
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.floats(0.0, 100.0),
)
def test_invariants(targets: list[tuple[float, float]], x: float, y: float, z: float) -> None:
    r = _result(final_targets=targets, final_position=(x, y, z))
    # The optimum is never worse than where the drone is.
    assert r.optimal_radius_m <= r.radius_m + 1e-8
    if r.ratio is not None:
        assert r.ratio >= 1.0 - 1e-8
    if r.covered:
        assert r.radius_m <= r.footprint_radius_m * (1 + 1e-9) + 2e-9
    else:
        assert r.radius_m >= r.footprint_radius_m - 2e-9
    assert parse_result(result_json(r)) == r


def test_numpy_inputs_are_accepted() -> None:
    r = _result(final_position=np.array([2.0, 2.0, 3.0]), final_targets=np.array(SQUARE))
    assert r == _result()


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"final_position": (0.0, math.nan, 1.0)}, "final_position"),
        ({"final_position": (0.0, 1.0)}, "final_position"),
        ({"final_position": (0.0, 0.0, -1.0)}, "final_position"),
        ({"final_targets": []}, "final_targets"),
        ({"final_targets": [(0.0, 0.0), (1.0, math.inf)]}, r"final_targets\[1\]"),
        ({"final_targets": [(0.0, 0.0, 0.0)]}, r"final_targets\[0\]"),
        ({"final_targets": [("1", "2")]}, r"final_targets\[0\]"),
        ({"camera_fov_rad": math.pi}, "camera_fov_rad"),
        ({"final_time_s": -1.0}, "final_time_s"),
        ({"time_to_converge_s": math.nan}, "time_to_converge_s"),
        ({"strategy": ""}, "strategy"),
        ({"converged": 1}, "converged"),
    ],
)
def test_bad_input_raises_naming_the_field(overrides: dict[str, Any], field: str) -> None:
    with pytest.raises(ResultError, match=field) as info:
        _result(**overrides)
    assert isinstance(info.value, RangecoverError)
