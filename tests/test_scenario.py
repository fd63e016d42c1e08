from __future__ import annotations

import math
from pathlib import Path

import pytest

from shared.errors import ScenarioError
from shared.scenario import load_scenario

pytestmark = pytest.mark.pure

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((REPO / "scenarios").glob("*.toml"))

MINIMAL = """
[mission]
name = "t"
[[beacon]]
id = "a"
position = [0.0, 0.0]
[[beacon]]
id = "b"
position = [4.0, 0.0]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_load(path: Path) -> None:
    scenario = load_scenario(path)
    assert len(scenario.beacons) >= 2
    assert len(set(scenario.beacon_ids())) == len(scenario.beacons)


def test_fig5_has_table2_defaults() -> None:
    s = load_scenario(REPO / "scenarios" / "fig5.toml")
    assert (s.drone.v_max, s.drone.u_max) == (0.5, 1.0)
    assert (s.navigation.d0_m, s.navigation.gamma, s.navigation.delta) == (1.0, 1.0, 0.1)
    assert s.navigation.k_estimates == 5
    assert s.drone.start == (0.0, 0.0)
    assert math.isclose(s.drone.heading_rad, 3 * math.pi / 2)
    assert all(0 <= b.position[0] <= 10 and 0 <= b.position[1] <= 10 for b in s.beacons)


def test_random_targets_follow_the_seed(tmp_path: Path) -> None:
    path = write(tmp_path, '[mission]\nname = "t"\n[targets]\ncount = 5\n')
    a, b = load_scenario(path, seed=3), load_scenario(path, seed=3)
    assert a.beacons == b.beacons
    assert load_scenario(path, seed=4).beacons != a.beacons
    assert a.mission.seed == 3


def test_drift_velocity_is_along_the_common_direction(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        '[mission]\nname = "t"\n[targets]\ncount = 20\nspeed_range = [0.0, 0.2]\n'
        "direction_rad = 1.5707963267948966\n",
    )
    for beacon in load_scenario(path).beacons:
        vx, vy = beacon.velocity
        assert abs(vx) < 1e-12
        assert 0.0 <= vy <= 0.2


BAD_CASES = [
    (
        "missing position",
        MINIMAL.replace("position = [4.0, 0.0]\n", ""),
        "[beacon #2] position",
        "is required",
    ),
    ("mistyped key", MINIMAL + "[drone]\nvmax = 1.0\n", "[drone] vmax", "unknown key"),
    ("mistyped value", MINIMAL + '[drone]\nv_max = "fast"\n', "[drone] v_max", "must be a number"),
    ("nan", MINIMAL + "[drone]\nu_max = nan\n", "[drone] u_max", "finite"),
    ("negative speed", MINIMAL + "[drone]\nv_max = -0.5\n", "[drone] v_max", "must be > 0"),
    (
        "z_min above z_max",
        MINIMAL + "[drone]\nz_min_m = 20.0\nz_max_m = 10.0\n",
        "[drone] z_min_m",
        "<= z_max_m",
    ),
    ("altitude outside", MINIMAL + "[drone]\naltitude_m = 50.0\n", "[drone] altitude_m", "within"),
    (
        "unknown plan after a stop",
        MINIMAL + '[drone]\nafter_stop = "hover"\n',
        "[drone] after_stop",
        "must be one of gather, cover",
    ),
    ("one target", MINIMAL.split('[[beacon]]\nid = "b"')[0], "at least 2 targets", "at least 2"),
    ("duplicate ids", MINIMAL.replace('id = "b"', 'id = "a"'), "[beacon #2] id", "duplicate"),
    ("bad id", MINIMAL.replace('id = "b"', 'id = "b/2"'), "[beacon #2] id", "letters"),
    ("bad vector", MINIMAL + "[drone]\nstart = [1.0]\n", "[drone] start", "array of 2"),
    (
        "bad area",
        "[targets]\ncount = 3\narea = [5.0, 0.0, 1.0, 1.0]\n",
        "[targets] area",
        "xmin < xmax",
    ),
    (
        "bad speed range",
        "[targets]\ncount = 3\nspeed_range = [0.3, 0.1]\n",
        "[targets] speed_range",
        "lo <= hi",
    ),
    (
        "negative sigma",
        MINIMAL + "[radio]\nshadowing_sigma_db = -1.0\n",
        "[radio] shadowing_sigma_db",
        "[0, 30]",
    ),
    (
        "zero dt",
        MINIMAL.replace('name = "t"', 'name = "t"\ndt_s = 0.0'),
        "[mission] dt_s",
        "(0, 10]",
    ),
    (
        "bad mission name",
        MINIMAL.replace('name = "t"', 'name = "a b"'),
        "[mission] name",
        "letters",
    ),
    ("unknown section", MINIMAL + "[camera]\nfov = 1.0\n", "camera", "unknown key"),
    ("bool as number", MINIMAL + "[drone]\nv_max = true\n", "[drone] v_max", "must be a number"),
    ("not toml", "[mission\nname=", "(file)", "not valid TOML"),
    (
        "segment of no time",
        MINIMAL + "segments = [{ velocity = [1.0, 0.0], duration_s = 0.0 }]\n",
        "segments[0] duration_s",
        "must be > 0",
    ),
    (
        "segments and a velocity",
        MINIMAL
        + "velocity = [0.1, 0.0]\nsegments = [{ velocity = [1.0, 0.0], duration_s = 1.0 }]\n",
        "[beacon #2] segments",
        "cannot go with a velocity",
    ),
    (
        "segment with a stray key",
        MINIMAL + "segments = [{ velocity = [1.0, 0.0], duration_s = 1.0, turn = 1 }]\n",
        "[beacon #2] segments",
        "each must be {velocity = [vx, vy], duration_s}",
    ),
    (
        "infinite segment velocity",
        MINIMAL + "segments = [{ velocity = [inf, 0.0], duration_s = 1.0 }]\n",
        "[beacon #2] segments[0] velocity",
        "must hold finite numbers",
    ),
    ("fading above 60", MINIMAL + "[radio]\nfading_k_db = 61.0\n", "[radio] fading_k_db", "or inf"),
    ("unknown preset", MINIMAL + '[radio]\npreset = "fast"\n', "[radio] preset", "one of paper"),
    (
        "spread of a preset above the exponent",
        MINIMAL + '[radio]\npreset = "field"\npath_loss_exponent = 0.2\n',
        "[radio] path_loss_exponent_spread = 0.3",
        "below path_loss_exponent",
    ),
    ("beacon not a table", MINIMAL + "[[beacon]]\n" + "[drone]\n", "[beacon #3] id", "is required"),
    ("beacons not an array", '[beacon]\nid = "a"\n', "[[beacon]]", "array of tables"),
    (
        "start outside the fence",
        MINIMAL + "[geofence]\ncircle = [10.0, 10.0, 1.0]\n",
        "[drone] start = [0.0, 0.0]",
        "inside the [geofence]",
    ),
    (
        "bad schedule",
        "[targets]\ncount = 3\nschedule = [[-1.0, 10.0]]\n",
        "[targets] schedule[0]",
        "speed_factor >= 0",
    ),
]


@pytest.mark.parametrize(("label", "text", "key", "rule"), BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_invalid_scenarios_name_file_key_and_rule(
    tmp_path: Path, label: str, text: str, key: str, rule: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(str(path) + ": "), message
    assert key in message, message
    assert rule in message, message
    assert "\n" not in message


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot be read"):
        load_scenario(tmp_path / "absent.toml")


def test_negative_seed_override_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="--seed"):
        load_scenario(write(tmp_path, MINIMAL), seed=-1)


def test_radio_preset_values_yield_to_the_keys_given(tmp_path: Path) -> None:
    text = MINIMAL + '[radio]\npreset = "field"\nloss_rate = 0.25\nfading_k_db = inf\n'
    radio = load_scenario(write(tmp_path, text)).radio
    assert (radio.loss_rate, radio.fading_k_db) == (0.25, math.inf)
    assert (radio.quantization_db, radio.sensitivity_dbm) == (1.0, -95.0)


def test_start_on_the_fence_edge_is_inside_as_the_drone_sees_it(tmp_path: Path) -> None:
    from drone.safety import contains, fence_of

    text = (
        MINIMAL
        + "[drone]\nstart = [6.0, 2.0]\n[geofence]\npolygon = [[0, 0], [6, 0], [6, 6], [0, 6]]\n"
    )
    scenario = load_scenario(write(tmp_path, text))
    fence = fence_of(scenario.geofence)
    assert fence is not None and contains(fence, *scenario.drone.start)
