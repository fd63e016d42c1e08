"""The launcher's exit code follows the result it prints: a drone that claimed its goal
while the recording shows no goal (say, the recorder stopped early) is exit 1."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.launcher import Launch, LaunchTimings, Say
from groundstation.recording.sinks import open_sink
from shared import keys
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.messages import DroneState, Truth, encode
from shared.scenario import load_scenario
from tests.mission_harness import write_scenario


def launch_with_recording(tmp_path: Path, modes: list[str], goal_at: int | None) -> Launch:
    path = write_scenario(tmp_path / "s.toml", name="exitcode", count=3)
    scenario = load_scenario(path)
    launch = Launch(
        scenario,
        path,
        time_scale=1.0,
        out_dir=tmp_path / "logs",
        strategy=None,
        seed=None,
        beacons_per_process=1,
        timings=LaunchTimings(),
        say=Say(True),
    )
    mission = scenario.mission.name
    with open_sink(launch.mcap_path, mission=mission) as sink:
        for i, mode in enumerate(modes):
            t = i * 100_000_000
            state = DroneState(
                drone="d1",
                seq=i,
                stamp_ns=t,
                position=(0.1 * i, 0.0, 1.0),
                heading_rad=0.0,
                speed_mps=0.5,
                mode=mode,
                goal_reached=i == goal_at,
            )
            sink.write(keys.drone_state(mission, "d1"), DroneState, encode(state), t, t)
            truth = Truth(id="d1", stamp_ns=t, position=(0.1 * i, 0.0, 1.0))
            sink.write(keys.truth_drone(mission, "d1"), Truth, encode(truth), t, t)
        for b in scenario.beacons:
            truth = Truth(id=b.id, stamp_ns=0, position=(1.0, 1.0))
            sink.write(keys.truth_beacon(mission, b.id), Truth, encode(truth), 0, 0)
    return launch


def test_exit_1_when_the_recording_shows_no_goal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    launch = launch_with_recording(tmp_path, ["IDLE", "NAVIGATING", "NAVIGATING"], None)
    assert launch._report(EXIT_OK, json_only=True) == EXIT_GOAL_FAILED
    assert '"converged":false' in capsys.readouterr().out


def test_exit_0_when_the_recording_holds_the_goal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    launch = launch_with_recording(tmp_path, ["IDLE", "NAVIGATING", "HOVERING"], 2)
    assert launch._report(EXIT_OK, json_only=True) == EXIT_OK
    assert '"converged":true' in capsys.readouterr().out
