"""The vehicle interface: the unicycle behind it flies as before; a lost link holds the
core and its return resumes it; the autopilot's telemetry as our message types."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from drone.autopilot_telemetry import telemetry_message
from drone.core import DroneCore, Mode
from drone.vehicle import Pose, Unicycle, VehicleCommand
from drone.vehicles import LinkWatch, SimulatedVehicle
from shared.messages import (
    AUTOPILOT_MESSAGE_TYPES,
    AutopilotHeartbeat,
    AutopilotStatusText,
    decode,
    encode,
)
from shared.scenario import parse_scenario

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
