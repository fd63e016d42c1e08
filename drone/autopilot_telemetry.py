"""The autopilot's own telemetry republished on Zenoh beside ours (so the recorder puts
it in the MCAP file as JSON channels): HEARTBEAT, LOCAL_POSITION_NED, ATTITUDE,
SYS_STATUS and STATUSTEXT, each as its message type of :mod:`shared.messages` on
``drone/<id>/autopilot/<name>`` (:func:`shared.keys.drone_autopilot`)."""

from __future__ import annotations

import math
from typing import Any

import zenoh

from drone.mavlink_link import mavlink, mavutil
from shared.keys import drone_autopilot
from shared.messages import (
    AUTOPILOT_MESSAGE_TYPES,
    AutopilotAttitude,
    AutopilotHeartbeat,
    AutopilotLocalPosition,
    AutopilotStatusText,
    AutopilotSysStatus,
    Message,
    encode,
)

_NAMES = {
    "HEARTBEAT": "heartbeat",
    "LOCAL_POSITION_NED": "local_position_ned",
    "ATTITUDE": "attitude",
    "SYS_STATUS": "sys_status",
    "STATUSTEXT": "statustext",
}
_AUTOPILOT = {mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot", mavlink.MAV_AUTOPILOT_PX4: "PX4"}


def _real(value: float) -> float:
    return float(value) if math.isfinite(value) else 0.0


def telemetry_message(drone: str, msg: Any, t_ns: int) -> tuple[str, Message] | None:
    """(key name, message) of one MAVLink message we republish; None for the others."""
    kind = msg.get_type()
    name = _NAMES.get(kind)
    if name is None:
        return None
    stamp = max(0, t_ns)
    out: Message
    if kind == "HEARTBEAT":
        out = AutopilotHeartbeat(
            drone=drone,
            stamp_ns=stamp,
            autopilot=_AUTOPILOT.get(msg.autopilot, str(msg.autopilot)),
            type=msg.type,
            base_mode=msg.base_mode,
            custom_mode=msg.custom_mode,
            system_status=msg.system_status,
            mode=mavutil.mode_string_v10(msg)[:256],
            armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        )
    elif kind == "LOCAL_POSITION_NED":
        fields = ("x", "y", "z", "vx", "vy", "vz")
        values = {f: _real(getattr(msg, f)) for f in fields}
        out = AutopilotLocalPosition(
            drone=drone, stamp_ns=stamp, time_boot_ms=msg.time_boot_ms, **values
        )
    elif kind == "ATTITUDE":
        fields = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")
        values = {f: _real(getattr(msg, f)) for f in fields}
        out = AutopilotAttitude(
            drone=drone, stamp_ns=stamp, time_boot_ms=msg.time_boot_ms, **values
        )
    elif kind == "SYS_STATUS":
        out = AutopilotSysStatus(
            drone=drone,
            stamp_ns=stamp,
            sensors_present=msg.onboard_control_sensors_present,
            sensors_enabled=msg.onboard_control_sensors_enabled,
            sensors_health=msg.onboard_control_sensors_health,
            load=msg.load,
            voltage_battery_mv=msg.voltage_battery,
            battery_remaining=msg.battery_remaining,
            drop_rate_comm=msg.drop_rate_comm,
            errors_comm=msg.errors_comm,
        )
    else:
        out = AutopilotStatusText(
            drone=drone, stamp_ns=stamp, severity=msg.severity, text=str(msg.text)[:256]
        )
    return name, out


class TelemetryPublisher:
    """Publishes each republished message on its key (one publisher per key)."""

    def __init__(self, session: zenoh.Session, mission: str, drone: str) -> None:
        self.drone = drone
        self._pubs = {
            name: session.declare_publisher(
                drone_autopilot(mission, drone, name),
                congestion_control=zenoh.CongestionControl.DROP,
            )
            for name in AUTOPILOT_MESSAGE_TYPES
        }

    def __call__(self, msg: Any, t_ns: int) -> None:
        made = telemetry_message(self.drone, msg, t_ns)
        if made is not None:
            name, message = made
            self._pubs[name].put(encode(message))

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
