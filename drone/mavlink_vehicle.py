"""A flight controller over MAVLink as the drone's vehicle (ArduPilot GUIDED, PX4 OFFBOARD).

:meth:`MavlinkVehicle.prepare` runs before the mission: the first heartbeat (which
autopilot: ArduPilot or PX4, said in the log), the telemetry streams, the parameters
and the fence (ArduPilot, drone.autopilot_setup, read back and checked), then GUIDED
(OFFBOARD), arm, and take-off to ``altitude_m``. Prearm failures (STATUSTEXT) are logged
as warnings as they come, so the operator sees why arming waits.

Then every tick: the pose from the newest LOCAL_POSITION_NED (the heading: the
unicycle's, integrated from the commands, which the autopilot's yaw follows), the truth
from SIMSTATE (a simulator only), and the core's command streamed as a velocity + yaw-
rate setpoint (drone.frames maps it). The core's mode picks the autopilot's: LANDING →
LAND, ABORTED → RTL (LAND when no home is known), HOLDING → zero velocity (the core
commands STOP). ``link_ok`` is false when nothing was heard for ``LINK_TIMEOUT_S``, or
when the setpoint sender process has died.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from drone.autopilot_setup import (
    ANSWER_TIMEOUT_S,
    ardupilot_params,
    fence_items,
    mission_points,
    read_fence,
    set_params,
    upload_fence,
    vertical_params,
)
from drone.core import Mode
from drone.frames import Geodetic, MissionFrame, ned_of_geodetic, setpoint_of_command
from drone.mavlink_link import GAP_MS, AutopilotError, MavlinkLink, mavlink, mavutil
from drone.vehicle import Pose, Unicycle, VehicleCommand
from shared.clock import NS_PER_S, MissionClock
from shared.scenario import Scenario
from shared.vehicle_config import endpoint_of

LINK_TIMEOUT_S = 1.0
ALTITUDE_TOL_M = 0.05
"""A goal altitude counts as reached within this (the EKF's altitude settles to a few
millimetres in SITL, never to the unicycle's micrometre)."""
POSITION_TOL_M = 0.05
"""A goal position counts as reached within this (the strategy's arrival, and the core's
goal once the vehicle has stayed near its stop): holding a position target, the EKF's
position is 0.024-0.032 m from it at the median and at most 0.034-0.037 m, 2-12 s after
a ``hold`` (SITL, five flights); a 5 mm arrival is met only when that wander happens to
come so close (6-24 s of small corrections near the centre, measured)."""
COVER_MARGIN_M = 0.1
"""Climbed above the coverage altitude: with a 90° camera it widens the footprint by
0.1 m, beyond the EKF's horizontal error against SITL's truth (at most 0.042 m over a
fig5 mission, 0.01-0.03 m typically)."""
POSITION_SD_M = 0.05
"""The EKF's horizontal position against SITL's truth while flying a fig5 mission: 0.018-
0.026 m at the median, 0.028-0.054 m at the 90th percentile, mostly a lag of 34-58 ms
along the track (four flights at time scales 5 and 10)."""
TAKEOFF_TOLERANCE_M = 0.1
HANDOVER_ABOVE_MIN_M = 0.5
STREAMS_HZ = {
    "HEARTBEAT": 10.0,
    "LOCAL_POSITION_NED": 20.0,
    "ATTITUDE": 20.0,
    "SIMSTATE": 20.0,
    "SYS_STATUS": 2.0,
}
"""Message rates asked for (Hz of the autopilot's time). The heartbeat at 10 Hz gives
mode changes to 0.1 s."""
MESSAGE_IDS = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "SIMSTATE": mavlink.MAVLINK_MSG_ID_SIMSTATE,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
}
GUIDED = {"ArduPilot": "GUIDED", "PX4": "OFFBOARD"}
SAY_AGAIN_NS = 10 * NS_PER_S
_log = logging.getLogger("rangecover.drone.autopilot")


class MavlinkVehicle:
    altitude_tol_m = ALTITUDE_TOL_M
    position_tol_m = POSITION_TOL_M
    cover_margin_m = COVER_MARGIN_M
    position_sd_m = POSITION_SD_M
    stalls = 0
    """The autopilot holds by itself after ``GUID_TIMEOUT`` without a setpoint."""

    def __init__(
        self,
        scenario: Scenario,
        clock: MissionClock,
        on_message: Callable[[Any, int], None] | None = None,
    ) -> None:
        self.scenario = scenario
        self.clock = clock
        d = scenario.drone
        origin = scenario.vehicle.origin or d.start
        self.frame = MissionFrame(origin[0], origin[1])
        self._limits = Unicycle.for_drone(d)
        self._forward = on_message
        self.link = MavlinkLink(endpoint_of(scenario.vehicle.connection), clock, self._on_message)
        self.home: Geodetic | None = None
        self.mode_name = ""
        self.armed = False
        self._core_mode: Mode | None = None
        self._planned_on: Pose | None = None
        """The pose of the newest ``pose_at``: the one the core planned this tick on."""
        self._hold: tuple[float, float] | None = None
        """The position kept while the core's command does not translate."""
        self._z = scenario.drone.altitude_m
        self._heading: float | None = None
        """The unicycle's heading: the direction the vehicle flies, turned exactly as
        the core commands (a multicopter changes its direction of travel at once; its
        nose, ATTITUDE's yaw, follows as the setpoint's yaw). None until the first
        command: the measured yaw."""
        self._said: dict[str, int] = {}
        """Each STATUSTEXT's last logging (mission ns): a repeated one is logged again
        only ``SAY_AGAIN_NS`` later (the arming retries repeat theirs twice a second)."""
        """The altitude kept while the core's command does not climb."""
        self.mode_changes: list[tuple[str, int, int]] = []
        """(autopilot mode asked for, mission ns asked, mission ns acknowledged)"""
        self._truth_lock = threading.Lock()
        self._truth_sink: Callable[[int, Pose], None] | None = None
        self._truth_every_ns = 0
        self._truth_sent_ns: int | None = None
        self.truth_failures = 0
        """Truth samples the sink raised on (the first logged; the count on close)."""

    # -- before the mission --------------------------------------------------------------
    def prepare(self, timeout_s: float = 120.0) -> None:
        """Heartbeat, streams, parameters, fence, GUIDED, arm, take-off (``timeout_s``
        of wall time for all of it)."""
        deadline = time.monotonic() + timeout_s
        name = self.link.wait_heartbeat(timeout_s)
        _log.info(f"autopilot: {name} (system {self.link.target[0]}), flying in {GUIDED[name]}")
        self.link.start()
        for kind, hz in STREAMS_HZ.items():
            self.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MESSAGE_IDS[kind], 1e6 / hz)
        self.home = self._wait_home(deadline)
        if name == "ArduPilot":
            fence = self.scenario.geofence
            set_params(self.link, ardupilot_params(self.scenario.drone, fence is not None))
            if fence is not None:
                self._fence(fence)
        self._arm(deadline)
        self._take_off(deadline)
        if name == "ArduPilot":
            set_params(self.link, vertical_params(self.scenario.drone))

    def _wait_home(self, deadline: float) -> Geodetic:
        while time.monotonic() < deadline:
            self.link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            time.sleep(0.1)
            entry = self.link.newest.get("HOME_POSITION")
            if entry is not None:
                msg = entry[0]
                home = Geodetic(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
                _log.info(f"autopilot home {home.lat_deg:.7f}, {home.lon_deg:.7f}")
                return home
        raise AutopilotError("home", "no HOME_POSITION (no position estimate)")

    def _fence(self, fence: Any) -> None:
        assert self.home is not None
        items = fence_items(fence, self.frame, self.home)
        upload_fence(self.link, items)
        back = read_fence(self.link)
        sent = mission_points(items, self.frame, self.home)
        got = mission_points(back, self.frame, self.home)
        if len(sent) != len(got) or any(
            abs(a - b) > 0.05
            for s, g in zip(sent, got, strict=True)
            for a, b in zip(s, g, strict=True)
        ):
            raise AutopilotError("fence read-back", f"sent {sent}, the autopilot holds {got}")
        self.fence_read_back = got
        set_params(self.link, {"FENCE_ENABLE": 1.0})
        _log.info(f"autopilot fence: {len(back)} item(s) uploaded, read back, enabled")

    def _arm(self, deadline: float) -> None:
        """GUIDED, then arm, retried until both hold (the EKF needs its position first;
        SITL's simulated RC may put the mode back once)."""
        wanted = GUIDED[self.link.autopilot]
        while time.monotonic() < deadline:
            if self.mode_name != wanted:
                self.set_mode(wanted)
            elif not self.armed:
                self.link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            else:
                _log.info(f"armed in {wanted} at t = {self.clock.now_s():.2f} s")
                return
            time.sleep(self.clock.wall_s(0.5))
        raise AutopilotError("arming", "not armed in time (see the PreArm messages)")

    def _take_off(self, deadline: float) -> None:
        """Take off to ``altitude_m``; return (the mission may start) once above
        ``z_min_m`` + ``HANDOVER_ABOVE_MIN_M``: the setpoints then hold ``altitude_m`` as
        the target, so the climb goes on while the drone navigates."""
        d = self.scenario.drone
        goal = d.altitude_m
        handover = min(goal - TAKEOFF_TOLERANCE_M, d.z_min_m + HANDOVER_ABOVE_MIN_M)
        self.takeoff_ns = self.clock.now_ns()
        self.link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, goal)
        while time.monotonic() < deadline:
            entry = self.link.newest.get("LOCAL_POSITION_NED")
            if entry is not None and -entry[0].z >= handover:
                self.airborne_ns = self.clock.now_ns()
                took = (self.airborne_ns - self.takeoff_ns) / NS_PER_S
                _log.info(f"took off: {-entry[0].z:.2f} m after {took:.1f} s, climbing to {goal} m")
                return
            time.sleep(self.clock.wall_s(0.1))
        raise AutopilotError("take-off", f"not at {goal} m in time")

    def set_mode(self, name: str) -> bool:
        """Ask for flight mode ``name``; True once acknowledged as accepted."""
        mapping = self.link.conn.mode_mapping() or {}
        if name not in mapping:
            raise AutopilotError("mode", f"{name} unknown to {self.link.autopilot}")
        asked = self.clock.now_ns()
        if self.link.autopilot == "PX4":
            self.link.send(lambda _mav: self.link.conn.set_mode(name))
            return True
        ack = self.link.request(
            lambda: self.link.conn.mav.command_long_send(
                *self.link.target,
                mavlink.MAV_CMD_DO_SET_MODE,
                0,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                mapping[name],
                0,
                0,
                0,
                0,
                0,
            ),
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_SET_MODE,
            ANSWER_TIMEOUT_S,
            tries=1,
        )
        ok = ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        if ok:
            self.mode_name = name
            self.mode_changes.append((name, asked, self.clock.now_ns()))
        return ok

    # -- telemetry -----------------------------------------------------------------------
    def _on_message(self, msg: Any, t_ns: int) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS:
            self.mode_name = mavutil.mode_string_v10(msg)
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "STATUSTEXT":
            level = (
                logging.WARNING if msg.severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO
            )
            _log.log(level, f"autopilot says: {msg.text}")
        elif kind == "SIMSTATE":
            self._hand_truth(t_ns)
        if self._forward is not None:
            self._forward(msg, t_ns)

    def _hand_truth(self, t_ns: int) -> None:
        with self._truth_lock:
            sink, sent = self._truth_sink, self._truth_sent_ns
            if sink is None or (sent is not None and t_ns - sent < self._truth_every_ns):
                return
            truth = self.truth_at(t_ns)
            if truth is None:
                return
            self._truth_sent_ns = t_ns
            try:
                sink(t_ns, truth)
            except Exception as exc:  # the receiving thread must live on
                if self.truth_failures == 0:
                    _log.warning(f"true pose not handed on: {exc}")
                self.truth_failures += 1

    # -- the vehicle interface -----------------------------------------------------------
    def pose_at(self, t_ns: int) -> Pose:
        self._planned_on = self._pose_now()
        return self._planned_on

    def _pose_now(self) -> Pose:
        position = self.link.newest.get("LOCAL_POSITION_NED")
        attitude = self.link.newest.get("ATTITUDE")
        if position is None or attitude is None:
            d = self.scenario.drone
            return Pose(d.start[0], d.start[1], 0.0, d.heading_rad)
        p = position[0]
        pose = self.frame.pose_of_ned(p.x, p.y, p.z, attitude[0].yaw)
        if self._heading is None:
            return pose
        return Pose(pose.x, pose.y, pose.z, self._heading)

    def truth_at(self, t_ns: int) -> Pose | None:
        sim = self.link.newest.get("SIMSTATE")
        position = self.link.newest.get("LOCAL_POSITION_NED")
        if sim is None or position is None or self.home is None:
            return None
        s = sim[0]
        north, east, _ = ned_of_geodetic(self.home, Geodetic(s.lat / 1e7, s.lng / 1e7))
        return self.frame.pose_of_ned(north, east, position[0].z, s.yaw)

    def truth_ahead(self, t_ns: int) -> Pose | None:
        return None  # SITL flies on by itself: its truth is streamed as it comes

    def stream_truth(self, sink: Callable[[int, Pose], None] | None, every_ns: int) -> bool:
        """SITL's truth as each SIMSTATE comes in (stamped with its receipt): the simulated
        radio hears the drone where SITL has it, whether or not the control loop keeps up
        (a truth published by the loop is as late as the loop: on 2 cores at speed-up 10
        its ticks came up to 2.3 s apart). Once this returns with None, the sink is not
        called again."""
        with self._truth_lock:
            self._truth_sink, self._truth_every_ns = sink, every_ns
            self._truth_sent_ns = None
        return True

    def limit(self, cmd: VehicleCommand) -> VehicleCommand:
        return self._limits.limit(cmd)

    def fly(self, t_ns: int, cmd: VehicleCommand, mode: Mode) -> None:
        if mode != self._core_mode:
            self._core_mode = mode
            # A new mode stops where the core planned it (the strategy's stop over the
            # centre, a hold): not where an earlier turn on the spot began.
            self._hold = None
            if mode in (Mode.LANDING, Mode.ABORTED):
                self.link.stream(None)
                wanted = "LAND" if mode == Mode.LANDING or self.home is None else "RTL"
                ok = self.set_mode(wanted)
                _log.warning(f"{mode}: autopilot to {wanted}" + ("" if ok else " refused"))
        if mode in (Mode.LANDING, Mode.LANDED, Mode.ABORTED):
            return
        now = self._pose_now()
        dt = self.scenario.mission.dt_s
        d = self.scenario.drone
        then = Unicycle(now, d.v_max, d.u_max, d.w_max, d.z_min_m, d.z_max_m).predict(cmd, dt)
        if cmd.v == 0.0:  # turning on the spot, climbing or stopped: stay over the point
            # the core planned the stop on that pose: it holds where the core stopped
            self._hold = self._hold or (self._planned_on or now).xy()
        else:
            self._hold = None
        if cmd.w != 0.0:
            self._z = then.z
        limits = (d.u_max, d.w_max)
        setpoint = setpoint_of_command(self.frame, now, cmd, then, self._hold, self._z, limits)
        self._heading = then.heading
        self.link.stream(setpoint)

    def link_ok(self, t_ns: int) -> bool:
        """Heard within ``LINK_TIMEOUT_S``, and the setpoint sender alive."""
        heard = self.link.heard_ns
        fresh = heard is not None and self.clock.now_ns() - heard <= LINK_TIMEOUT_S * NS_PER_S
        return fresh and self.link.sender_ok

    def close(self) -> None:
        self.link.stream(None)
        self.link.close()
        stamps = self.link.setpoints_ns
        rate = setpoint_rate(stamps)
        if rate is not None:
            hz, largest_ms, gaps = rate
            at = max(range(1, len(stamps)), key=lambda i: stamps[i] - stamps[i - 1])
            _log.info(
                f"setpoints: {len(stamps)} at {hz:.1f} Hz, largest gap {largest_ms:.0f} ms"
                f" (ending t = {stamps[at] / NS_PER_S:.1f} s), {gaps} gaps > {GAP_MS:g} ms"
                " (mission time)"
            )
        if self.link.gaps:
            listed = ", ".join(
                f"{ms:.0f} ms at t = {t / NS_PER_S:.1f} s"
                + ("" if queued is None else f" ({queued:.0f} ms wall waiting for a CPU)")
                for t, ms, queued in self.link.gaps[:20]
            )
            _log.info(f"setpoint gaps > {GAP_MS:g} ms: {listed}")
        for wanted, asked, acked in self.mode_changes:
            _log.info(f"mode {wanted}: acknowledged {(acked - asked) / 1e6:.0f} ms after asked")
        if self.truth_failures:
            _log.warning(f"true pose: {self.truth_failures} sample(s) not handed on")


def setpoint_rate(stamps_ns: list[int]) -> tuple[float, float, int] | None:
    """(rate in Hz, largest gap in ms, gaps over ``GAP_MS``) of a setpoint stream."""
    if len(stamps_ns) < 2:
        return None
    gaps = [(b - a) / 1e6 for a, b in itertools.pairwise(stamps_ns)]
    span_s = (stamps_ns[-1] - stamps_ns[0]) / NS_PER_S
    return (len(gaps) / span_s, max(gaps), sum(1 for g in gaps if g > GAP_MS))
