"""``simulate``: determinism, bad input (exit 2, one line), invariants, blindness."""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drone.core import Decision, DroneCore
from drone.strategies import STRATEGIES
from drone.strategies.base import Plan, Strategy, View
from drone.vehicle import Pose, VehicleCommand
from groundstation.cli import main as cli_main
from groundstation.simulate import SimulationRun, simulate
from shared.result import parse_result, result_json
from shared.scenario import Scenario, load_scenario, parse_scenario
from tests.mission_harness import run_module

pytestmark = pytest.mark.pure

REPO = Path(__file__).resolve().parent.parent
FIG5 = REPO / "scenarios" / "fig5.toml"
FIG7 = REPO / "scenarios" / "fig7.toml"

GOOD = """
[mission]
name = "t"
duration_s = 5.0
[drone]
{drone}
[[beacon]]
id = "a"
position = [3.0, 4.0]
[[beacon]]
id = "{second}"
position = [6.0, 1.0]
"""


def simulate_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return run_module("groundstation", "simulate", *args)


def test_same_seed_gives_byte_identical_json() -> None:
    first = simulate_cli(str(FIG5), "--json")
    second = simulate_cli(str(FIG5), "--json")
    assert first.stdout == second.stdout
    assert first.stderr == "" and first.returncode in (0, 1)
    lines = first.stdout.splitlines()
    assert len(lines) == 1
    data = json.loads(lines[0])
    assert data["strategy"] == "pursuit" and len(data["final_targets"]) == 10
    other = simulate_cli(str(FIG5), "--json", "--seed", "2")
    assert json.loads(other.stdout)["final_targets"] != data["final_targets"]


def test_in_process_runs_are_deterministic_with_noise() -> None:
    sc = parse_scenario(
        {
            "mission": {"duration_s": 10.0, "seed": 4},
            "radio": {"shadowing_sigma_db": 2.0},
            "targets": {"count": 5},
        },
        "noisy.toml",
    )
    a, b = simulate(sc), simulate(sc)
    assert result_json(a.result) == result_json(b.result)
    assert (a.poses == b.poses).all()
    c = simulate(sc.with_seed(5))
    assert result_json(c.result) != result_json(a.result)


def test_the_run_record_has_one_row_per_step() -> None:
    sc = load_scenario(FIG7).with_seed(3)
    run = simulate(sc)
    n = len(run.times)
    assert n == 1201 and run.times[-1] == pytest.approx(120.0)
    assert run.poses.shape == (n, 4) and run.commands.shape == (n, 3)
    assert run.targets.shape == (n, 10, 2) and run.max_range.shape == (n,)
    assert len(run.modes) == len(run.farthest) == n
    assert run.mobile and run.exit_code == 0 and set(run.modes) == {"FOLLOWING"}
    # the group drifts toward +x: the last recorded targets are the result's
    final = parse_result(result_json(run.result)).final_targets
    assert [c for p in final for c in p] == pytest.approx(run.targets[-1].ravel(), abs=1e-6)
    assert (run.targets[-1, :, 0] >= run.targets[0, :, 0]).all()


class StopAtOnce(Strategy):
    name = "stop-at-once"

    def plan(self, view: View) -> Plan:
        return Plan(command=VehicleCommand(0.0, 0.0, 0.0), converged=True, altitude_m=6.0)


def test_a_static_goal_reached_ends_the_run_with_exit_0(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(STRATEGIES, StopAtOnce.name, StopAtOnce)
    run = simulate(load_scenario(FIG5), strategy=StopAtOnce.name)
    assert run.goal_reached and run.exit_code == 0
    assert run.result.converged and run.result.time_to_converge_s == 0.0
    assert run.result.final_position[2] == pytest.approx(6.0)
    assert run.result.final_time_s == pytest.approx(1.0)  # 1 m up at 1 m/s
    assert run.modes[-1] == "HOVERING"


def test_human_summary_and_exit_code(capsys: pytest.CaptureFixture[str]) -> None:
    code = cli_main(["simulate", str(FIG7)])
    out = capsys.readouterr()
    assert code == 0
    assert "followed the group for 120.0 s" in out.out and "ratio" in out.out
    assert out.err == ""  # no progress bar when stderr is not a terminal
    # a group declared walking, found standing: the run says it converged
    code = cli_main(["simulate", str(FIG5.parent / "declared_walking.toml")])
    out = capsys.readouterr()
    assert code == 0
    said = r"goal reached: yes, stopped at \d+\.\d s, ended at 120\.0 s in mode HOVERING"
    assert re.search(said, out.out)


BAD_CASES = {
    "missing key": (GOOD.replace("position = [6.0, 1.0]\n", ""), "[beacon #2] position"),
    "mistyped key": (GOOD.format(drone="v_maxx = 1.0", second="b"), "[drone] v_maxx"),
    "wrong type": (GOOD.format(drone='v_max = "fast"', second="b"), "[drone] v_max"),
    "NaN": (GOOD.format(drone="v_max = nan", second="b"), "[drone] v_max"),
    "negative speed": (GOOD.format(drone="v_max = -0.5", second="b"), "[drone] v_max"),
    "z_min > z_max": (
        GOOD.format(drone="z_min_m = 10.0\nz_max_m = 5.0", second="b"),
        "[drone] z_min_m",
    ),
    "duplicate ids": (GOOD.format(drone="", second="a"), "[beacon #2] id"),
    "fewer than two targets": (
        GOOD.format(drone="", second="b").split('[[beacon]]\nid = "b"')[0],
        "[[beacon]] / [targets] count",
    ),
    "unknown strategy": (GOOD.format(drone='strategy = "magic"', second="b"), "[drone] strategy"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_scenarios_exit_2_with_one_line(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text, key = BAD_CASES[case]
    if "{drone}" in text:
        text = text.format(drone="", second="b")
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    code = cli_main(["simulate", str(path), "--json"])
    out = capsys.readouterr()
    assert code == 2
    assert out.out == ""
    lines = out.err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"error: {path}: {key}")


def test_unknown_strategy_flag_names_the_known_ones_without_traceback() -> None:
    proc = simulate_cli(str(FIG5), "--strategy", "nope")
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == (
        f"error: {FIG5}: strategy = 'nope': unknown strategy (known: {', '.join(STRATEGIES)})\n"
    )


# -- invariants on random scenarios ----------------------------------------------------


class RecordingCore(DroneCore):
    """Records every argument the simulation hands the core, and every decision."""

    def __init__(self, scenario: Scenario, strategy: str | None = None) -> None:
        super().__init__(scenario, strategy)
        self.observed: list[tuple[Any, ...]] = []
        self.stepped: list[tuple[Any, ...]] = []
        self.decisions: list[Decision] = []

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> bool:
        self.observed.append((beacon, rssi_dbm, t_s))
        return super().observe(beacon, rssi_dbm, t_s)

    def step(self, t_s: float, pose: Pose) -> Decision:
        self.stepped.append((t_s, pose))
        decision = super().step(t_s, pose)
        self.decisions.append(decision)
        return decision


def run_recorded(sc: Scenario) -> tuple[SimulationRun, RecordingCore]:
    cores: list[RecordingCore] = []

    def factory(scenario: Scenario, strategy: str | None) -> DroneCore:
        core = RecordingCore(scenario, strategy)
        cores.append(core)
        return core

    return simulate(sc, core_factory=factory), cores[0]


random_scenarios = st.builds(
    lambda m, seed, v, u, w, zmin, zspan, sigma, speed, dur, heading: parse_scenario(
        {
            "mission": {"duration_s": dur, "seed": seed},
            "drone": {
                "v_max": v,
                "u_max": u,
                "w_max": w,
                "z_min_m": zmin,
                "z_max_m": zmin + zspan,
                "altitude_m": zmin + zspan / 2,
                "heading_rad": heading,
            },
            "radio": {"shadowing_sigma_db": sigma},
            "targets": {"count": m, "speed_range": [0.0, speed]},
        },
        "random.toml",
    ),
    m=st.integers(2, 6),
    seed=st.integers(0, 10_000),
    v=st.floats(0.1, 2.0),
    u=st.floats(0.1, 3.0),
    w=st.floats(0.1, 2.0),
    zmin=st.floats(0.5, 5.0),
    zspan=st.floats(0.0, 20.0),
    sigma=st.sampled_from([0.0, 2.0]),
    speed=st.sampled_from([0.0, 0.0, 0.2]),
    dur=st.floats(1.0, 8.0),
    heading=st.floats(-7.0, 7.0),
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sc=random_scenarios)
def test_invariants_on_random_scenarios(sc: Scenario) -> None:
    run, core = run_recorded(sc)
    d = sc.drone
    assert ((run.poses[:, 2] >= d.z_min_m) & (run.poses[:, 2] <= d.z_max_m)).all()
    for decision in core.decisions:
        c = decision.command
        assert abs(c.u) <= d.u_max and 0.0 <= c.v <= d.v_max and abs(c.w) <= d.w_max
        # the paper strategy climbs only once stopped (Algorithm 1); pursuit may climb
        # while it flies (eq. 1 as a whole)
        if core.strategy_name == "paper":
            assert c.w == 0.0 or (c.u == 0.0 and c.v == 0.0)
    assert (abs(run.commands[:, 0]) <= d.u_max).all() and (run.commands[:, 1] <= d.v_max).all()
    assert not math.isnan(run.result.radius_m)


def test_the_core_never_receives_a_true_target_position() -> None:
    sc = parse_scenario(
        {"mission": {"duration_s": 20.0}, "targets": {"count": 6, "speed_range": [0.0, 0.2]}},
        "blind.toml",
    )
    run, core = run_recorded(sc)
    truths = {tuple(p) for step in run.targets for p in step}
    coords = {c for p in truths for c in p}
    for beacon, rssi, t in core.observed:
        assert type(beacon) is str and type(rssi) is float and type(t) is float
        assert rssi not in coords
    for t, pose in core.stepped:
        assert type(t) is float and type(pose) is Pose
        assert (pose.x, pose.y) not in truths
        assert pose.x not in coords and pose.y not in coords
    assert len(core.observed) == 6 * 201 and len(core.stepped) == 201


def test_the_geofence_holds_in_simulation() -> None:
    # The optimum lies outside the fence: the drone must press against it, never cross.
    sc = parse_scenario(
        {
            "mission": {"name": "fence", "duration_s": 40.0, "seed": 3},
            "geofence": {"circle": [0.0, 0.0, 3.0]},
            "targets": {"count": 6},
        },
        "fence.toml",
    )
    run = simulate(sc)
    radius = np.hypot(run.poses[:, 0], run.poses[:, 1])
    assert radius.max() <= 3.0 + 1e-9
    assert radius.max() > 2.5  # it did try to go out
