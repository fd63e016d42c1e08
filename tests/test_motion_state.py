"""The motion detector (drone.motion_state) on synthetic readings, and the detected state
steering the mission (stop and go, a static group never treated as moving)."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import msgspec
import numpy as np
import pytest

from drone.motion_state import MotionDetector, MotionStateConfig
from groundstation.experiments.runs import CaseTask, case_scenario
from groundstation.simulate import simulate
from shared.coverage import group_walks, in_view, motion_figures
from shared.scenario import parse_scenario
from tests.motion_readings import DT, MODEL, TARGETS, Z, drive, figure_eight

pytestmark = pytest.mark.pure

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.mark.parametrize("seed", range(4))
def test_a_static_group_under_two_db_is_never_called_moving(seed: int) -> None:
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=False)
    changes, _ = drive(detector, np.zeros_like(TARGETS), 90.0, 2.0, seed)
    assert changes == []
    assert detector.tests > 60  # it did test, every second
    assert not detector.beacon_moving(np.arange(4)).any()


@pytest.mark.parametrize("told_m", [0.0, 0.05])
def test_a_noise_free_static_group_read_from_a_lagging_pose_is_still_only_when_told(
    told_m: float,
) -> None:
    # Readings tagged with the drone's place 0.1 s before on a figure-eight (an
    # autopilot's pose lags its flight; 0.034-0.058 s measured on SITL, more behind a
    # slow link): a detector that takes the tags as exact sees the lag's error turn and
    # change with the path and calls the static group walking; told the tags' 5 cm
    # error, it keeps the group still.
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=False)
    still = np.zeros_like(TARGETS)
    changes, _ = drive(
        detector, still, 90.0, 0.0, 1, tag_lag_s=0.1, pose_var_m2=told_m**2, path=figure_eight
    )
    assert detector.tests > 60
    assert (changes == []) == (told_m > 0.0)


def test_a_noise_free_walk_is_found_through_a_5_cm_pose_error() -> None:
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=False)
    walk = np.tile([0.15, 0.05], (4, 1))
    changes, _ = drive(
        detector, walk, 30.0, 0.0, 1, tag_lag_s=0.1, pose_var_m2=0.05**2, path=figure_eight
    )
    assert changes and changes[0] < 15.0


def test_a_group_that_starts_walking_is_found_moving_and_one_that_stops_standing() -> None:
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=False)
    walk = np.tile([0.15, 0.05], (4, 1))
    still, where = drive(detector, np.zeros_like(TARGETS), 20.0, 0.5, 1)
    assert still == []
    started, where = drive(detector, walk, 20.0, 0.5, 2, t0=20.0, start=where)
    # within the time the drone is given to follow a group that walks on (20 s at 2 dB)
    assert len(started) == 1 and started[0] - 20.0 <= 20.0
    assert detector.moving
    assert detector.beacon_moving(np.arange(4)).any()
    # readings from before the change are not tested against the new state, and the
    # onset precedes the true start of the walk
    assert detector.since_s == started[0]
    assert detector.onset_s <= 20.0
    # the tracker's constant-velocity fit still holds the walk when the group stops
    stopped, _ = drive(
        detector, np.zeros_like(TARGETS), 30.0, 0.5, 3, t0=40.0, start=where, held=walk
    )
    assert len(stopped) == 1 and stopped[0] - 40.0 <= 20.0
    assert not detector.moving
    assert not detector.beacon_moving(np.arange(4)).any()


def test_the_declaration_is_only_the_initial_state() -> None:
    detector = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
    assert detector.moving
    changes, _ = drive(detector, np.zeros_like(TARGETS), 30.0, 0.5, 4, tell_velocity=False)
    # a "moving" group whose tracker holds no walk: rest is weighed against the slowest
    # walk (min_speed_mps), which 30 s of readings at 0.5 dB do not tell from rest, so
    # the state stays as declared (nothing seen contradicts it)…
    assert changes == []
    # …and noise-free they do: the group declared walking that stands is found standing
    # (its tracker holding it at 0.4 mm/s, as a moving fit holds a standing target)…
    standing = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
    creep = np.tile([4e-4, 0.0], (4, 1))
    still = np.zeros_like(TARGETS)
    changes, _ = drive(standing, still, 30.0, 0.0, 4, held=creep)
    assert len(changes) == 1 and changes[0] < 10.0
    assert not standing.moving
    # …and stays standing: the creep it was held at is no walk to walk on with
    later, _ = drive(standing, still, 30.0, 0.0, 5, t0=30.0, held=creep)
    assert later == [] and not standing.moving
    walking = MotionDetector(MODEL, MotionStateConfig(), 8, moving=True)
    told = np.tile([0.15, 0.0], (4, 1))

    # the tracker still holds the walk it learnt, but the targets stand: rest wins
    rng = np.random.default_rng(5)
    slots = np.arange(4)
    flips = []
    for i in range(300):
        t = i * DT
        angle = 0.5 * t / 3.0
        x, y = 5.0 + 3.0 * math.cos(angle), 5.0 + 3.0 * math.sin(angle)
        d2 = ((TARGETS - (x, y)) ** 2).sum(axis=1) + Z * Z
        rssi = MODEL.mean_rssi(d2) + rng.normal(0.0, 0.5, 4)
        walking.append(slots, np.column_stack([np.full(4, t), np.full(4, x), np.full(4, y),
                                               np.full(4, Z), rssi]))  # fmt: skip
        if walking.update(t, slots, TARGETS, told, np.zeros(4), np.ones(4, bool), 0.25):
            flips.append(t)
    assert len(flips) == 1 and not walking.moving


def test_motion_figures_from_truth_and_modes() -> None:
    times = np.arange(0.0, 10.0, 1.0)
    x = np.array([0, 1, 2, 3, 3, 3, 3, 4, 5, 6], dtype=float)
    targets = np.stack([x, np.zeros(10)], axis=1)[:, None, :]
    walks = group_walks(times, targets)
    assert walks.tolist() == [False, True, True, True, False, False, False, True, True, True]
    modes = ["FOLLOWING"] * 5 + ["HOVERING"] * 3 + ["FOLLOWING"] * 2
    assert motion_figures(times, targets, modes) == (1.0, 1.0)
    never = ["FOLLOWING"] * 4 + ["NAVIGATING"] * 3 + ["HOVERING"] * 3
    assert motion_figures(times, targets, never) == (None, None)
    static = np.zeros((10, 1, 2))
    assert motion_figures(times, static, ["HOVERING"] * 10) == (None, None)


def _stop_and_go(sigma_db: float, seed: int) -> dict[str, object]:
    return {
        "mission": {"name": "stop-and-go", "duration_s": 75.0, "seed": seed},
        "drone": {"start": [0.0, 0.0], "heading_rad": 4.71238898038469, "strategy": "pursuit"},
        "radio": {"shadowing_sigma_db": sigma_db, "rate_hz": 10.0},
        "targets": {
            "count": 6,
            "area": [0.0, 0.0, 10.0, 10.0],
            "speed_range": [0.05, 0.2],
            "direction_rad": 0.0,
            "schedule": [[1.0, 25.0], [0.0, 30.0], [1.0, 20.0]],
        },
    }


def test_a_group_that_stops_is_hovered_over_and_followed_when_it_walks_on() -> None:
    run = simulate(parse_scenario(_stop_and_go(0.0, 1), "stop-and-go test"))
    r = run.result
    assert r.stop_to_hover_s is not None and r.stop_to_hover_s <= 20.0
    assert r.start_to_follow_s is not None and r.start_to_follow_s <= 10.0
    modes = list(run.modes)
    assert modes[0] == "FOLLOWING" and modes[-1] == "FOLLOWING"
    assert "HOVERING" in modes
    estimate = run.last_decision
    assert estimate is not None
    states = [b.moving for b in estimate.estimates]
    assert states and all(s is not None for s in states) and any(states)


def test_a_group_declared_walking_that_stands_is_hovered_over_and_converged() -> None:
    # scenarios/declared_walking.toml: Fig. 5's group declared to walk at up to 0.2 m/s,
    # standing for the whole mission. The moving fit holds each target at a few mm/s,
    # and against that held walk rest gains nothing; weighed against the slowest walk
    # instead, rest wins
    data = tomllib.loads((SCENARIOS / "declared_walking.toml").read_text())
    data["mission"]["duration_s"] = 40.0
    run = simulate(parse_scenario(data, "declared_walking.toml"))
    assert run.mobile  # declared so
    assert "FOLLOWING" in run.modes and run.modes[-1] == "HOVERING"
    r = run.result
    assert r.converged and r.covered
    assert r.time_to_converge_s is not None and r.time_to_converge_s <= 30.0


@pytest.mark.parametrize("noise_seed", [1, 11])
def test_a_group_that_walks_on_after_a_stop_at_two_db_is_followed_within_20_s(
    noise_seed: int,
) -> None:
    # scenarios/stop_and_go.toml at 2 dB: the stop is found and the static fit holds the
    # group; when it walks on (80 s) the fit's residuals correlate along the path. Read as
    # a field of the place, that stops the motion detector and the walk is never followed
    # (these noise seeds).
    run = simulate(case_scenario(CaseTask("stop_and_go.toml", "pursuit", 2.0, noise_seed)))
    modes = dict(zip(np.round(run.times, 1), run.modes, strict=True))
    assert modes[79.9] != "FOLLOWING"  # the stop was found, and the group held still
    follow = run.result.start_to_follow_s
    assert follow is not None and follow <= 20.0


@pytest.mark.parametrize("noise_seed", [1, 16])
def test_a_group_found_standing_stays_in_view_when_told_to_cover_it(noise_seed: int) -> None:
    # scenarios/stop_and_go.toml at 2 dB with [drone] after_stop = "cover": from the stop
    # found (61 / 54 s) to the walk resuming (80 s) every target stays in the footprint
    # (gathering low instead, the drone has them all in view 3.2 / 6.6 % of that time).
    # At 2 dB the stop is found in 11 of noise seeds 1-20 (these two among them); in 10
    # of the 11 every target stays in view, in the other (seed 5) 99 % of that time.
    scenario = case_scenario(CaseTask("stop_and_go.toml", "pursuit", 2.0, noise_seed))
    drone = msgspec.structs.replace(scenario.drone, after_stop="cover")
    run = simulate(dataclasses.replace(scenario, drone=drone))
    modes, times = list(run.modes), np.asarray(run.times)
    assert "NAVIGATING" in modes  # the stop was found
    standing = (times >= times[modes.index("NAVIGATING")]) & (times < 80.0)
    seen = in_view(run.poses[:, :3], run.targets, drone.camera_fov_rad)
    assert seen[standing].all()


@pytest.mark.parametrize("noise_seed", [5, 15])
def test_a_group_that_stops_for_good_at_two_db_is_not_called_walking_on(noise_seed: int) -> None:
    # stop_and_go's group with no walk after the stop (found at 55 / 68 s). The window that
    # showed the stop began before it: a static fit fed the walk's last readings from its
    # start reads them as a drift, and so does one that takes any correlation not shown to
    # be the place's by 5 for a walk (seed 15: walking again). Over noise seeds 1-30 the
    # stop is found in 18 runs and the group never called walking again in any of them.
    data = tomllib.loads((SCENARIOS / "stop_and_go.toml").read_text())
    data["mission"]["duration_s"] = 130.0
    data["radio"]["shadowing_sigma_db"] = 2.0
    data["targets"]["schedule"] = [[1.0, 40.0], [0.0, 90.0]]
    scenario = parse_scenario(data, "stop for good")  # the group drawn from the file's seed
    mission = msgspec.structs.replace(scenario.mission, seed=noise_seed)
    run = simulate(dataclasses.replace(scenario, mission=mission), to_end=True)
    modes = list(run.modes)
    assert "NAVIGATING" in modes  # the stop was found…
    found = modes.index("NAVIGATING")
    assert "FOLLOWING" not in modes[found:]  # …and the group never called walking again


def test_a_straggler_walking_back_while_the_group_is_held_still_is_followed() -> None:
    # scenarios/straggler.toml at 2 dB, noise seed 13: the group is found standing at 36 s
    # (the straggler stands 30–50 s) and the straggler walks back 50–80 s; the static
    # fit's residuals then drift along the path, and the group must be followed again
    # before the straggler stops (here at 73 s). Over noise seeds 1-50 the group is found
    # standing before 80 s in 21 runs and followed again before 80 s in 8 of them.
    run = simulate(case_scenario(CaseTask("straggler.toml", "pursuit", 2.0, 13)))
    times = np.asarray(run.times)
    held = [t for t, m in zip(times, run.modes, strict=True) if m == "NAVIGATING"]
    assert held and held[0] < 80.0
    again = [t for t, m in zip(times, run.modes, strict=True) if m == "FOLLOWING" and t > held[0]]
    assert again and again[0] < 80.0


def test_a_walking_group_whose_walker_is_held_at_the_wrong_velocity_is_not_called_standing() -> (
    None
):
    # scenarios/fig7.toml at 2 dB, noise seed 27: the group walks throughout; at 39 s the
    # target walking fastest (0.19 m/s) was held at 0.10 m/s, rest beat that held walk by
    # 8.9–9.5 nats while its own walk beat rest at Λ 8.6–10.2, and the group was called
    # standing (the drone then gathered at 2 m and climbed to 27 m to find it again).
    run = simulate(case_scenario(CaseTask("fig7.toml", "pursuit", 2.0, 27)))
    assert set(run.modes) == {"FOLLOWING"}


@pytest.mark.parametrize("noise_seed", [5, 6, 43])
def test_a_walking_group_is_not_called_standing_on_a_walk_held_from_the_past(
    noise_seed: int,
) -> None:
    # scenarios/fig7.toml at 2 dB: rest is weighed against the walk the tracker held at
    # each window's start. Seeds 5 and 6: one target's rest alone called the group
    # standing at 62 / 101 s (seed 6: standing in truth, held at 0.34 m/s 24 s before, 23
    # nats), so no one target counts for more than half where two or more walk. Seed
    # 43: held at rest at a window's start with no information, the weighed fit's steps
    # ended above rest at 27 s (its cost is bounded by the walk held exactly).
    run = simulate(case_scenario(CaseTask("fig7.toml", "pursuit", 2.0, noise_seed)))
    assert set(run.modes) == {"FOLLOWING"}


@pytest.mark.parametrize("seed", [1, 2])
def test_a_static_group_under_two_db_is_never_treated_as_moving(seed: int) -> None:
    data = {
        "mission": {"name": "static", "duration_s": 60.0, "seed": seed},
        "drone": {"start": [0.0, 0.0], "heading_rad": 4.71238898038469, "strategy": "pursuit"},
        "radio": {"shadowing_sigma_db": 2.0, "rate_hz": 10.0},
        "targets": {"count": 8, "area": [0.0, 0.0, 10.0, 10.0]},
    }
    run = simulate(parse_scenario(data, "static test"), to_end=True)
    assert not run.mobile
    assert "FOLLOWING" not in run.modes
    decision = run.last_decision
    assert decision is not None
    assert [b.moving for b in decision.estimates] == [False] * 8


def test_a_static_group_on_a_correlated_field_is_never_treated_as_moving() -> None:
    # The field's trend along the path fits a walk: the field preset, 30 targets, seed 1
    # was declared walking at 50 s when the detector ran on it.
    data = {
        "mission": {"name": "static", "duration_s": 70.0, "seed": 1},
        "drone": {"start": [0.0, 0.0], "heading_rad": 4.71238898038469, "strategy": "pursuit"},
        "radio": {"preset": "field", "rate_hz": 10.0},
        "targets": {"count": 30, "area": [0.0, 0.0, 10.0, 10.0]},
    }
    run = simulate(parse_scenario(data, "static field test"), to_end=True)
    assert "FOLLOWING" not in run.modes
    decision = run.last_decision
    assert decision is not None
    assert not any(b.moving for b in decision.estimates)
