"""The vehicle of ``[vehicle]`` (or ``--vehicle``), ready to fly and closed afterwards."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import zenoh

from drone.vehicles import Vehicle
from shared.clock import MissionClock
from shared.scenario import Scenario


@contextmanager
def flown_vehicle(
    session: zenoh.Session, scenario: Scenario, clock: MissionClock
) -> Iterator[Vehicle | None]:
    """None for the unicycle (the node makes it); a prepared (armed, airborne)
    :class:`~drone.mavlink_vehicle.MavlinkVehicle` for ``mavlink``, whose telemetry is
    republished on Zenoh while the block runs."""
    if scenario.vehicle.kind != "mavlink":
        yield None
        return
    from drone.autopilot_telemetry import TelemetryPublisher
    from drone.mavlink_vehicle import MavlinkVehicle

    telemetry = TelemetryPublisher(session, scenario.mission.name, scenario.drone.id)
    try:
        vehicle = MavlinkVehicle(scenario, clock, telemetry)
        try:
            vehicle.prepare()
            yield vehicle
        finally:
            vehicle.close()
    finally:
        telemetry.close()
