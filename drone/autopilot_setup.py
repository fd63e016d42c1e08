"""What the drone sets on an ArduPilot flight controller before it flies (pure) and the
two exchanges that set it: parameters and the fence (MAVLink's mission protocol with
``mission_type`` FENCE).

The unicycle's limits become the autopilot's: v̄ → ``WPNAV_SPEED`` (GUIDED velocity
control is limited by it), w̄ → ``WPNAV_SPEED_UP`` / ``WPNAV_SPEED_DN`` (once
airborne), ū → ``ATC_RATE_Y_MAX``. The failsafes: our heartbeat
lost for ``FS_GCS_TIMEOUT`` → RTL (``FS_GCS_ENABLE`` 1); no setpoint for
``GUID_TIMEOUT`` → the autopilot stops by itself. ``[geofence]`` becomes an inclusion
circle or polygon, with the altitude fence at ``z_max_m`` + 1 m; a breach → RTL or LAND
(``FENCE_ACTION`` 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drone.frames import Geodetic, MissionFrame, geodetic_of_ned, ned_of_geodetic
from drone.mavlink_link import AutopilotError, MavlinkLink, mavlink
from shared.scenario import DroneConfig, GeofenceConfig

FS_GCS_TIMEOUT_S = 5.0
"""Longer than the longest link cut we ride out (3 s) plus the 1 s we wait to call it lost."""
GUID_TIMEOUT_S = 1.0
ACCEL_CMSS = 500.0
JERK_MSSS = 20.0
"""Horizontal acceleration (cm/s²) and jerk (m/s³) limits: the unicycle stops at once;
with ArduCopter's defaults (250, 5) it overshoots a stop from v̄ = 0.5 m/s by 0.2 m."""
ANSWER_TIMEOUT_S = 2.0
"""Mission seconds to wait for one answer of the autopilot (resent up to 3 times)."""
FENCE_CIRCLE = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
FENCE_VERTEX = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_MISSION = mavlink.MAV_MISSION_TYPE_FENCE


ACCEL_Z_CMSS = 500.0
JERK_Z_MSSS = 50.0
"""Vertical acceleration (cm/s²) and jerk (m/s³) limits: the core sizes a climb to stop
at its goal within one period from w̄; with ArduCopter's defaults (100, 5) the altitude
of a fig5 mission on SITL swung 3.7-5.2 m about a 4.4 m goal for 15 s, with these
4.2-4.8 m."""


def vertical_params(drone: DroneConfig) -> dict[str, float]:
    """w̄ as the autopilot's climb and descent limits, and its vertical acceleration and
    jerk (set once airborne: the take-off climbs at the autopilot's own speed, the
    unicycle starts at altitude)."""
    return {
        "WPNAV_SPEED_UP": drone.w_max * 100.0,
        "WPNAV_SPEED_DN": drone.w_max * 100.0,
        "WPNAV_ACCEL_Z": ACCEL_Z_CMSS,
        "PILOT_ACCEL_Z": ACCEL_Z_CMSS,
        "PSC_JERK_Z": JERK_Z_MSSS,
    }


def ardupilot_params(drone: DroneConfig, fenced: bool) -> dict[str, float]:
    """The parameters we set before arming, by name."""
    params = {
        "WPNAV_SPEED": drone.v_max * 100.0,
        "ATC_RATE_Y_MAX": math.degrees(drone.u_max),
        "WPNAV_ACCEL": ACCEL_CMSS,
        "PSC_JERK_XY": JERK_MSSS,
        "FS_GCS_ENABLE": 1.0,
        "FS_GCS_TIMEOUT": FS_GCS_TIMEOUT_S,
        "GUID_TIMEOUT": GUID_TIMEOUT_S,
    }
    if fenced:
        params |= {
            "FENCE_TYPE": 5.0,  # max altitude (1) + inclusion circles and polygons (4)
            "FENCE_ALT_MAX": drone.z_max_m + 1.0,
            "FENCE_ACTION": 1.0,
        }
    return params


@dataclass(frozen=True)
class FenceItem:
    command: int
    param1: float
    """A circle's radius (m), or a polygon's vertex count."""
    point: Geodetic


def fence_items(fence: GeofenceConfig, frame: MissionFrame, home: Geodetic) -> list[FenceItem]:
    """The mission-protocol items of ``[geofence]``, in the mission frame at ``home``."""

    def at(x: float, y: float) -> Geodetic:
        north, east = frame.ned_of_xy(x, y)
        return geodetic_of_ned(home, north, east)

    if fence.circle is not None:
        x, y, r = fence.circle
        return [FenceItem(FENCE_CIRCLE, r, at(x, y))]
    vertices = fence.polygon or ()
    return [FenceItem(FENCE_VERTEX, float(len(vertices)), at(x, y)) for x, y in vertices]


def mission_points(
    items: list[FenceItem], frame: MissionFrame, home: Geodetic
) -> list[tuple[float, float, float]]:
    """(x, y, param1) of each fence item in the mission frame (read-back check)."""
    out = []
    for item in items:
        north, east, _ = ned_of_geodetic(home, item.point)
        x, y = frame.xy_of_ned(north, east)
        out.append((x, y, item.param1))
    return out


def set_params(link: MavlinkLink, params: dict[str, float]) -> None:
    """Set each parameter and check the autopilot's echo of it."""
    for name, value in params.items():
        raw = name.encode()

        def send(name: bytes = raw, value: float = value) -> None:
            link.conn.mav.param_set_send(*link.target, name, value, mavlink.MAV_PARAM_TYPE_REAL32)

        echo = link.request(
            send,
            _is("PARAM_VALUE", param_id=name),
            ANSWER_TIMEOUT_S,
        )
        if echo is None:
            raise AutopilotError(f"parameter {name}", "no PARAM_VALUE answer")
        if not math.isclose(echo.param_value, value, rel_tol=1e-4, abs_tol=1e-4):
            raise AutopilotError(f"parameter {name}", f"set {value:g}, reads {echo.param_value:g}")


def _is(kind: str, **fields: Any) -> Any:
    def accepts(msg: Any) -> bool:
        return msg.get_type() == kind and all(getattr(msg, k) == v for k, v in fields.items())

    return accepts


def _is_request(seq: int) -> Any:
    def accepts(msg: Any) -> bool:
        return (
            msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")
            and msg.mission_type == FENCE_MISSION
            and msg.seq == seq
        )

    return accepts


def upload_fence(link: MavlinkLink, items: list[FenceItem]) -> None:
    """Write the fence items with the mission protocol; raise unless acknowledged."""
    mav = link.conn.mav
    target = link.target
    ack = link.expect(_is("MISSION_ACK", mission_type=FENCE_MISSION))
    try:
        first = link.request(
            lambda: mav.mission_count_send(*target, len(items), FENCE_MISSION),
            _is_request(0),
            ANSWER_TIMEOUT_S,
        )
        if first is None:
            raise AutopilotError("fence upload", "the autopilot asked for no item")
        for seq, item in enumerate(items):
            following = _is_request(seq + 1) if seq + 1 < len(items) else None

            def send(seq: int = seq, item: FenceItem = item) -> None:
                _send_item(link, seq, item)

            def send_locked(_mav: Any, seq: int = seq, item: FenceItem = item) -> None:
                _send_item(link, seq, item)

            if following is None:
                link.send(send_locked)
            elif link.request(send, following, ANSWER_TIMEOUT_S) is None:
                raise AutopilotError("fence upload", f"no request after item {seq}")
        answer = ack.get(timeout=link.clock.wall_s(ANSWER_TIMEOUT_S * 3))
    except Exception as exc:  # queue.Empty on the final ack
        if isinstance(exc, AutopilotError):
            raise
        raise AutopilotError("fence upload", "no MISSION_ACK") from None
    finally:
        link.forget(ack)
    if answer.type != mavlink.MAV_MISSION_ACCEPTED:
        raise AutopilotError("fence upload", f"refused (MAV_MISSION_RESULT {answer.type})")


def _send_item(link: MavlinkLink, seq: int, item: FenceItem) -> None:
    link.conn.mav.mission_item_int_send(
        *link.target,
        seq,
        mavlink.MAV_FRAME_GLOBAL,
        item.command,
        0,
        0,
        item.param1,
        0.0,
        0.0,
        0.0,
        round(item.point.lat_deg * 1e7),
        round(item.point.lon_deg * 1e7),
        0.0,
        FENCE_MISSION,
    )


def read_fence(link: MavlinkLink) -> list[FenceItem]:
    """The fence the autopilot holds, read back item by item."""
    mav = link.conn.mav
    target = link.target
    count = link.request(
        lambda: mav.mission_request_list_send(*target, FENCE_MISSION),
        _is("MISSION_COUNT", mission_type=FENCE_MISSION),
        ANSWER_TIMEOUT_S,
    )
    if count is None:
        raise AutopilotError("fence read-back", "no MISSION_COUNT")
    items = []
    for seq in range(count.count):

        def ask(seq: int = seq) -> None:
            mav.mission_request_int_send(*target, seq, FENCE_MISSION)

        item = link.request(
            ask, _is("MISSION_ITEM_INT", mission_type=FENCE_MISSION, seq=seq), ANSWER_TIMEOUT_S
        )
        if item is None:
            raise AutopilotError("fence read-back", f"no item {seq}")
        point = Geodetic(item.x / 1e7, item.y / 1e7)
        items.append(FenceItem(item.command, float(item.param1), point))
    link.send(lambda m: m.mission_ack_send(*target, mavlink.MAV_MISSION_ACCEPTED, FENCE_MISSION))
    return items
