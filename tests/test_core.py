"""DroneCore: the mode machine, its commands, and dropped inputs counted by reason."""

from __future__ import annotations

import math

import pytest

from drone.core import Decision, DroneCore, Mode
from drone.pose_trail import TRAIL_S
from drone.strategies import STRATEGIES
from drone.strategies.base import Plan, Strategy, View
from drone.vehicle import Pose, Unicycle, VehicleCommand
from shared.radio import RadioModel
from shared.scenario import Scenario, parse_scenario

pytestmark = pytest.mark.pure

TARGETS = [(-3.0, 0.0), (3.0, 0.0), (0.0, 1.0)]


def scenario(**drone: object) -> Scenario:
    beacons = [{"id": f"b{i}", "position": list(p)} for i, p in enumerate(TARGETS)]
    return parse_scenario({"drone": drone, "beacon": beacons}, "test.toml")


class StopAtOnce(Strategy):
    """A test strategy: converged at the first step, wants altitude 7 m."""

    name = "stop-at-once"

    def plan(self, view: View) -> Plan:
        return Plan(command=VehicleCommand(0.0, 0.0, 0.0), converged=True, altitude_m=7.0)


@pytest.fixture
def stop_at_once(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setitem(STRATEGIES, StopAtOnce.name, StopAtOnce)
    return StopAtOnce.name


def feed(core: DroneCore, pose: Pose, t: float) -> None:
    model = RadioModel()
    for i, (x, y) in enumerate(TARGETS):
        core.observe(f"b{i}", model.rssi_dbm(math.dist((x, y), pose.xy()) + 0.0), t)


def fly(core: DroneCore, steps: int, z: float = 5.0, t0: float = 0.0) -> list[Decision]:
    sc = scenario()
    d = sc.drone
    car = Unicycle(Pose(0.0, 0.0, z, 0.0), d.v_max, d.u_max, d.w_max, d.z_min_m, d.z_max_m)
    out = []
    for i in range(steps):
        t = t0 + 0.1 * i
        feed(core, car.pose, t)
        decision = core.step(t, car.pose)
        out.append(decision)
        car.apply(decision.command, 0.1)
    return out


def test_idle_until_start_then_navigates() -> None:
    core = DroneCore(scenario())
    first = fly(core, 3)
    assert all(d.mode == Mode.IDLE and d.command == VehicleCommand(0, 0, 0) for d in first)
    assert first[-1].farthest is not None and len(first[-1].estimates) == 3
    assert core.command("start") == (True, Mode.NAVIGATING, None)
    assert core.command("start") == (True, Mode.NAVIGATING, None)  # idempotent
    decision = fly(core, 1, t0=1.0)[0]
    assert decision.mode == Mode.NAVIGATING and decision.command.v == 0.5


def test_unknown_command_names_the_known_ones() -> None:
    core = DroneCore(scenario())
    assert core.command("fly") == (
        False,
        Mode.IDLE,
        "unknown command 'fly'; known: start, hold, resume, land, abort",
    )


def test_hold_and_resume_return_to_the_previous_mode() -> None:
    core = DroneCore(scenario())
    core.command("start")
    assert core.command("hold") == (True, Mode.HOLDING, None)
    held = fly(core, 3)
    assert all(d.mode == Mode.HOLDING and d.command == VehicleCommand(0, 0, 0) for d in held)
    assert held[-1].estimates  # still listening while holding
    assert core.command("resume") == (True, Mode.NAVIGATING, None)
    ok, mode, error = core.command("resume")
    assert not ok and mode == Mode.NAVIGATING and error is not None and "not holding" in error


def test_hold_refused_before_start() -> None:
    ok, mode, error = DroneCore(scenario()).command("hold")
    assert (ok, mode) == (False, Mode.IDLE) and error is not None


def test_land_descends_at_full_rate_to_z_min_then_landed() -> None:
    core = DroneCore(scenario(z_min_m=2.0, w_max=1.0))
    core.command("start")
    assert core.command("land") == (True, Mode.LANDING, None)
    decisions = fly(core, 40, z=5.0)
    ws = [d.command.w for d in decisions if d.mode == Mode.LANDING]
    assert ws[:29] == [-1.0] * 29  # 3 m at 1 m/s, 0.1 s steps
    assert decisions[-1].mode == Mode.LANDED
    assert core.command("land")[0] is False


def test_abort_stops_everything_at_once() -> None:
    core = DroneCore(scenario())
    core.command("start")
    fly(core, 5)
    assert core.command("abort") == (True, Mode.ABORTED, None)
    after = fly(core, 3, t0=1.0)
    assert all(d.mode == Mode.ABORTED and d.command == VehicleCommand(0, 0, 0) for d in after)
    assert core.command("start")[0] is False


def test_converged_strategy_leads_to_the_vertical_phase_then_hovering(stop_at_once: str) -> None:
    core = DroneCore(scenario(), strategy=stop_at_once)
    core.command("start")
    decisions = fly(core, 40, z=5.0)
    assert decisions[0].mode == Mode.ASCENDING and decisions[0].stopped
    assert all(d.command.u == 0 and d.command.v == 0 for d in decisions)
    assert all(0 < d.command.w <= 1.0 for d in decisions if d.mode == Mode.ASCENDING)
    assert decisions[-1].mode == Mode.HOVERING and decisions[-1].goal_reached
    reached = next(i for i, d in enumerate(decisions) if d.goal_reached)
    assert reached == 20  # 2 m at 1 m/s


def test_mobile_group_follows_and_never_stops(stop_at_once: str) -> None:
    sc = parse_scenario({"targets": {"count": 3, "speed_range": [0.0, 0.2]}}, "t.toml")
    core = DroneCore(sc, strategy=stop_at_once)
    assert core.mobile
    assert core.command("start") == (True, Mode.FOLLOWING, None)
    assert core.step(0.0, Pose(0, 0, 5, 0)).mode == Mode.FOLLOWING


def test_bad_samples_are_dropped_and_counted_by_reason() -> None:
    core = DroneCore(scenario(max_beacons=3))
    assert core.observe("b0", -50.0, 1.0)
    assert not core.observe("b0", math.nan, 1.1)
    assert not core.observe("b0", math.inf, 1.1)
    assert not core.observe("b0", 300.0, 1.1)
    assert not core.observe("b/0", -50.0, 1.1)
    assert not core.observe("", -50.0, 1.1)
    assert not core.observe("b0", -50.0, math.nan)
    assert not core.observe("b0", -50.0, -1.0)
    assert not core.observe("b0", -50.0, 0.5)
    assert not core.observe("b0", True, 2.0)
    assert not core.observe(None, -50.0, 2.0)  # type: ignore[arg-type]
    assert core.observe("b1", -50.0, 1.0) and core.observe("b2", -50.0, 1.0)
    assert not core.observe("b3", -50.0, 1.0)
    assert dict(core.dropped) == {
        "rssi/nonfinite": 3,
        "rssi/range": 1,
        "rssi/id": 3,
        "rssi/time": 2,
        "rssi/stale": 1,
        "beacon/overflow": 1,
    }


def test_bad_poses_and_times_are_dropped_with_a_stop() -> None:
    core = DroneCore(scenario())
    core.command("start")
    fly(core, 2)
    for pose, t in [
        (Pose(math.nan, 0.0, 5.0, 0.0), 1.0),
        (Pose(0.0, 0.0, 5.0, math.inf), 1.0),
        (Pose(0.0, 0.0, 5.0, 0.0), math.nan),
        ("not a pose", 1.0),
    ]:
        decision = core.step(t, pose)  # type: ignore[arg-type]
        assert decision.command == VehicleCommand(0, 0, 0)
        assert decision.mode == Mode.NAVIGATING
    assert core.step(0.0, Pose(0, 0, 5, 0)).command == VehicleCommand(0, 0, 0)
    assert core.dropped == {"step/invalid": 4, "step/stale": 1}


def test_forget_stops_using_a_beacon() -> None:
    core = DroneCore(scenario())
    fly(core, 2)
    core.forget("b0")
    decision = core.step(0.3, Pose(0, 0, 5, 0))
    assert {e.beacon for e in decision.estimates} == {"b1", "b2"}


def test_the_core_keeps_no_scenario_and_no_target_list() -> None:
    core = DroneCore(scenario())
    held = [v for v in vars(core).values() if isinstance(v, Scenario)]
    assert held == []
    assert "beacons" not in vars(core) and "_scenario" not in vars(core)


class CruiseThenSettle(Strategy):
    """A test strategy: cruises (orbit command, z_max, revisit 120 s) for its first 80
    plans, then navigates straight on."""

    name = "cruise-then-settle"
    calls = 0

    def plan(self, view: View) -> Plan:
        self.calls += 1
        if self.calls <= 80:
            return Plan(
                command=VehicleCommand(0.5, 0.5, 0.0),
                cruising=True,
                altitude_m=8.0,
                revisit_s=120.0,
            )
        return Plan(command=VehicleCommand(0.0, 0.5, 0.0))


def test_cruising_climbs_first_then_orbits_and_descends_when_it_ends(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(STRATEGIES, CruiseThenSettle.name, CruiseThenSettle)
    core = DroneCore(scenario(), strategy=CruiseThenSettle.name)
    core.command("start")
    decisions = fly(core, 140, z=5.0)
    cruising = decisions[:80]
    assert all(d.mode == Mode.CRUISING and d.revisit_s == 120.0 for d in cruising)
    # 3 m up at 1 m/s, vertically alone, then the orbit command
    assert all(d.command == VehicleCommand(0.0, 0.0, 1.0) for d in cruising[:30])
    assert all(d.command == VehicleCommand(0.5, 0.5, 0.0) for d in cruising[31:])
    after = decisions[80:]
    assert all(d.mode == Mode.NAVIGATING and d.revisit_s is None for d in after)
    # back down to the navigation altitude (5 m) before flying on
    assert all(d.command.w < 0 and d.command.v == 0 for d in after[:29])
    assert all(d.command == VehicleCommand(0.0, 0.5, 0.0) for d in after[31:])


def test_hold_and_resume_while_cruising(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(STRATEGIES, CruiseThenSettle.name, CruiseThenSettle)
    core = DroneCore(scenario(), strategy=CruiseThenSettle.name)
    core.command("start")
    fly(core, 5)
    assert core.mode == Mode.CRUISING
    assert core.command("start") == (True, Mode.CRUISING, None)
    assert core.command("hold") == (True, Mode.HOLDING, None)
    assert core.command("resume") == (True, Mode.CRUISING, None)


def test_observe_fast_path_and_checked_path_agree() -> None:
    # A known id with plain floats takes the fast path; the same sample as ints or a
    # numpy float takes the checked one: same outcome either way.
    import numpy as np

    core = DroneCore(scenario())
    assert core.observe("b0", -50.0, 1.0)
    assert core.observe("b0", -50, 1)  # ints are numbers too
    assert core.observe("b0", np.float64(-50.0), np.float64(1.5))
    assert not core.observe("b0", -50.0, 1.2)  # stale either way
    assert not core.observe("b0", 51.0, 2.0)
    assert dict(core.dropped) == {"rssi/stale": 1, "rssi/range": 1}
    decision = core.step(2.0, Pose(0.0, 0.0, 5.0, 0.0))
    assert [e.beacon for e in decision.estimates] == ["b0"]


def test_a_sample_older_than_the_drones_trail_is_dropped_as_late() -> None:
    core = DroneCore(scenario())
    core.step(40.0, Pose(0.0, 0.0, 5.0, 0.0))
    assert not core.observe("b0", -50.0, 40.0 - TRAIL_S - 0.1)
    assert core.observe("b1", -50.0, 40.0 - TRAIL_S + 0.1)  # the trail still places it
    assert dict(core.dropped) == {"rssi/late": 1}


def test_a_late_sample_is_ranged_at_the_altitude_it_was_taken_at() -> None:
    # The drone climbs 5 → 15 m over 10 s hearing nothing (a stalled link); then a
    # sample taken at 1 s (at 6 m) arrives: its ground range is that of 6 m, not 15 m.
    model = RadioModel()
    late, on_time = DroneCore(scenario()), DroneCore(scenario())
    for core in (late, on_time):
        core.step(0.0, Pose(0.0, 0.0, 5.0, 0.0))
    on_time.step(1.0, Pose(0.0, 0.0, 6.0, 0.0))
    rssi = model.rssi_dbm(10.0)  # 10 m away in 3D: 8 m on the ground from 6 m up
    assert on_time.observe("b0", rssi, 1.0)
    for t in range(1, 11):
        late.step(float(t), Pose(0.0, 0.0, 5.0 + t, 0.0))
    assert late.observe("b0", rssi, 1.0)
    expected = on_time.step(1.1, Pose(0.0, 0.0, 6.0, 0.0)).ranges
    got = late.step(10.1, Pose(0.0, 0.0, 15.0, 0.0)).ranges
    assert expected is not None and got is not None
    assert got.d[0] == pytest.approx(expected.d[0], rel=0.02)
    assert expected.d[0] == pytest.approx(8.0, rel=0.05)
