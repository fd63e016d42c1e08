"""The vehicle interface: the unicycle behind it flies as before; a lost link holds the
core and its return resumes it; the autopilot's telemetry as our message types."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from drone.autopilot_telemetry import telemetry_message
from drone.core import SETTLE_S, Decision, DroneCore, Mode
from drone.vehicle import Pose, Unicycle, VehicleCommand
from drone.vehicles import LinkWatch, SimulatedVehicle
from groundstation.simulate import simulate
from shared.messages import (
    AUTOPILOT_MESSAGE_TYPES,
    AutopilotHeartbeat,
    AutopilotStatusText,
    decode,
    encode,
)
from shared.scenario import parse_scenario

pytestmark = pytest.mark.pure

SCENARIO = parse_scenario({"targets": {"count": 3}})


def test_the_simulated_vehicle_flies_each_command_until_the_next_tick() -> None:
    start = Pose(0.0, 0.0, 5.0, 0.0)
    reference = Unicycle(start, 0.5, 1.0, 1.0, 2.0, 30.0)
    vehicle = SimulatedVehicle(Unicycle(start, 0.5, 1.0, 1.0, 2.0, 30.0))
    commands = [
        VehicleCommand(0.3, 0.5, 0.0),
        VehicleCommand(-1.0, 0.2, 0.0),
        VehicleCommand(0, 0, 1),
    ]
    t = 0
    for cmd in commands * 5:
        assert vehicle.pose_at(t) == reference.pose
        vehicle.fly(t, cmd, Mode.NAVIGATING)
        reference.apply(cmd, 0.1)
        t += 100_000_000
    assert vehicle.pose_at(t) == reference.pose
    assert vehicle.truth_at(t) == reference.pose and vehicle.link_ok(t)


def test_the_truth_of_the_next_tick_is_known_once_its_command_is_flown() -> None:
    """What the node publishes ahead for the simulated beacons is, bit for bit, the pose
    the next tick finds: on time, late (flown for checked_s, then held) or not flown."""
    start = Pose(0.0, 0.0, 5.0, 0.0)
    vehicle = SimulatedVehicle(Unicycle(start, 0.5, 1.0, 1.0, 2.0, 30.0), checked_s=0.2)
    assert vehicle.truth_ahead(100_000_000) == start
    t = 0
    for cmd, late in ((VehicleCommand(0.3, 0.5, 0.2), 1), (VehicleCommand(-1.0, 0.4, 0.0), 3)):
        vehicle.pose_at(t)
        vehicle.fly(t, cmd, Mode.NAVIGATING)
        ahead = vehicle.truth_ahead(t + late * 100_000_000)
        t += late * 100_000_000
        assert vehicle.pose_at(t) == ahead
    assert ahead.x != start.x and ahead.heading != start.heading


def test_a_lost_link_holds_the_core_and_its_return_resumes_it() -> None:
    core = DroneCore(SCENARIO)
    core.command("start")
    watch = LinkWatch()
    watch.update(True, 0, core)
    assert core.mode == Mode.NAVIGATING
    watch.update(False, 1_000_000_000, core)
    assert core.mode == Mode.HOLDING and core.dropped["vehicle/link_lost"] == 1
    watch.update(False, 2_000_000_000, core)  # still lost: counted once
    assert core.dropped["vehicle/link_lost"] == 1
    watch.update(True, 3_000_000_000, core)
    assert core.mode == Mode.NAVIGATING


def test_a_hold_the_operator_asked_for_is_not_resumed_by_the_link() -> None:
    core = DroneCore(SCENARIO)
    core.command("start")
    core.command("hold")
    watch = LinkWatch()
    watch.update(False, 0, core)
    watch.update(True, 1, core)
    assert core.mode == Mode.HOLDING
    core.command("resume")
    watch.update(False, 2, core)
    core.command("land")  # the operator lands during the outage: it stays landing
    watch.update(True, 3, core)
    assert core.mode == Mode.LANDING


def test_the_core_takes_a_vehicle_altitude_tolerance_and_cover_margin() -> None:
    core = DroneCore(SCENARIO, altitude_tol_m=0.05, cover_margin_m=0.1)
    core.command("start")
    core.command("land")
    decision = core.step(0.0, Pose(0.0, 0.0, SCENARIO.drone.z_min_m + 0.04, 0.0))
    assert decision.mode == Mode.LANDED  # within 5 cm of z_min: there
    strict = DroneCore(SCENARIO)
    strict.command("start")
    strict.command("land")
    assert strict.step(0.0, Pose(0.0, 0.0, SCENARIO.drone.z_min_m + 0.04, 0.0)).mode == Mode.LANDING
    # an autopilot's LAND that went through z_min between two ticks: landed
    below = strict.step(0.1, Pose(0.0, 0.0, SCENARIO.drone.z_min_m - 0.3, 0.0))
    assert below.mode == Mode.LANDED and below.command.w == 0.0


STATIC = parse_scenario(
    {
        "mission": {"name": "t", "duration_s": 60.0, "seed": 3, "dt_s": 0.1},
        "drone": {"start": [0.0, 0.0], "strategy": "pursuit"},
        "radio": {"shadowing_sigma_db": 0.0},
        "targets": {"count": 3, "area": [0.0, 0.0, 6.0, 6.0]},
    }
)
GOLDEN_RAD = math.pi * (3.0 - math.sqrt(5.0))


class _HeldCore(DroneCore):
    """A core that sees its pose as a position-holding vehicle reports it: within 0.5 m
    of the centre, ``error_m`` off the unicycle's, in a direction that turns by the golden
    angle every step (the reported pose never settles), and, from the strategy's stop,
    ``overshoot_m`` further along +x for ``overshoot_steps`` steps (braking past the
    point, then back)."""

    def __init__(
        self, error_m: float, overshoot_m: float, overshoot_steps: int, position_tol_m: float
    ) -> None:
        super().__init__(STATIC, altitude_tol_m=0.05, position_tol_m=position_tol_m)
        self.error_m, self.overshoot_m, self.overshoot_steps = error_m, overshoot_m, overshoot_steps
        self.steps = 0
        self.since_stop: int | None = None
        self.modes: list[Mode] = []
        self.center: tuple[float, float] | None = None
        self.stop_distance: float | None = None
        """The reported pose's distance to the strategy's centre when it stopped."""

    def step(self, t_s: float, pose: Pose) -> Decision:
        a = GOLDEN_RAD * self.steps
        self.steps += 1
        x, y = pose.x, pose.y
        if self.center is not None and math.dist(self.center, (x, y)) < 0.5:
            x += self.error_m * math.cos(a)
            y += self.error_m * math.sin(a)
        if self.since_stop is not None:
            self.since_stop += 1
            if self.since_stop <= self.overshoot_steps:
                x += self.overshoot_m
        decision = super().step(t_s, Pose(x, y, pose.z, pose.heading))
        if decision.stopped and self.since_stop is None:
            self.since_stop = 0
            assert decision.center is not None
            self.stop_distance = math.dist((x, y), decision.center)
        self.center = decision.center or self.center
        self.modes.append(decision.mode)
        return decision


def _fly_held(
    tol: float, overshoot_steps: int = 0, must_converge: bool = True
) -> tuple[float | None, _HeldCore]:
    """The static mission flown with a vehicle holding to 3 cm: (stop time, its core)."""
    made: list[_HeldCore] = []

    def factory(scenario: object, strategy: str | None) -> DroneCore:
        made.append(_HeldCore(0.03, 0.1, overshoot_steps, tol))
        return made[0]

    run = simulate(STATIC, core_factory=factory)
    assert run.result.converged or not must_converge
    return run.stop_time_s if run.result.converged else None, made[0]


def test_a_vehicle_position_tolerance_is_the_strategy_arrival() -> None:
    # Without the tolerance the strategy waits for a reported pose within 5 mm of the
    # centre, which a pose 3 cm off in a turning direction gives only by chance: later,
    # or not within the mission at all.
    strict_s, _ = _fly_held(0.0, must_converge=False)
    tolerant_s, core = _fly_held(0.05)
    assert tolerant_s is not None
    assert strict_s is None or tolerant_s < strict_s
    assert core.stop_distance is not None and 0.005 < core.stop_distance <= 0.05


def test_the_goal_waits_until_the_vehicle_has_settled_back_at_its_stop() -> None:
    # 10 cm past the stop for 8 steps (braking), then back within the tolerance: the goal
    # once it has stayed there SETTLE_S (10 steps)
    for overshoot in (0, 8):
        _, core = _fly_held(0.05, overshoot_steps=overshoot)
        assert core.since_stop is not None
        after_stop = core.modes[len(core.modes) - 1 - core.since_stop :]
        assert after_stop[-1] == Mode.HOVERING
        assert after_stop.count(Mode.HOVERING) == 1  # the run ends at the goal
        assert len(after_stop) - 1 >= overshoot + round(SETTLE_S / STATIC.mission.dt_s)


def _mavlink(message: object) -> object:
    """``message`` packed and parsed back, as the receiver gets it."""
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    return link.parse_char(message.pack(link))  # type: ignore[attr-defined]


def test_the_autopilot_telemetry_becomes_our_message_types() -> None:
    beat = _mavlink(
        mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 128 | 1, 4, 4, 3
        )
    )
    name, message = telemetry_message("d1", beat, 5) or ("", None)
    assert name == "heartbeat" and isinstance(message, AutopilotHeartbeat)
    assert message.mode == "GUIDED" and message.armed and message.autopilot == "ArduPilot"
    text = _mavlink(mav.MAVLink_statustext_message(4, b"PreArm: Need Position Estimate"))
    name, said = telemetry_message("d1", text, 6) or ("", None)
    assert isinstance(said, AutopilotStatusText) and said.text.startswith("PreArm")
    position = _mavlink(mav.MAVLink_local_position_ned_message(10, 1, 2, -3, math.nan, 0, 0))
    name, pos = telemetry_message("d1", position, 7) or ("", None)
    assert name == "local_position_ned"
    for made in (message, said, pos):
        assert decode(type(made), encode(made)) == made
    assert telemetry_message("d1", _mavlink(mav.MAVLink_system_time_message(1, 2)), 8) is None


@pytest.mark.parametrize("name", sorted(AUTOPILOT_MESSAGE_TYPES))
def test_every_autopilot_type_rejects_garbage(name: str) -> None:
    from shared.errors import MessageError

    with pytest.raises(MessageError):
        decode(AUTOPILOT_MESSAGE_TYPES[name], b'{"drone": "d1", "stamp_ns": -1}')
