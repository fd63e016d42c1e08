"""The MAVLink connection to a flight controller: a receiver thread, a heartbeat thread,
and the setpoint stream in a process of its own (drone.setpoint_sender).

- The receiver keeps the newest message of each type (with its receipt time on the
  mission clock), hands the autopilot's telemetry to ``on_message`` (the drone
  republishes it on Zenoh) and wakes whoever waits for an answer (:meth:`MavlinkLink.
  expect`): command acks, parameter values, the fence protocol.
- The heartbeat thread sends ours every ``HEARTBEAT_PERIOD_S`` of mission time: the
  autopilot runs at the same speed-up as the mission (SITL), so its failsafe timers
  count the same seconds.
- The setpoint sender streams the current setpoint every ``SETPOINT_PERIOD_S`` of
  mission time, out of reach of the drone's interpreter lock. When it has died,
  :attr:`MavlinkLink.sender_ok` is false (the vehicle reports the link lost, and the
  drone holds) and :meth:`MavlinkLink.stream` sends each setpoint it is given from this
  process, once.

We are system 255 (ArduPilot's ``SYSID_MYGCS``): our heartbeat is what its GCS failsafe
watches; component 191, an onboard computer.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from drone.frames import Setpoint
from drone.setpoint_sender import (
    GAP_MS,
    POSITION_VELOCITY_YAW_MASK,
    SETPOINT_PERIOD_S,
    SenderError,
    SenderReport,
    SetpointSender,
)
from drone.vehicles import AutopilotError
from shared.clock import NS_PER_S, MissionClock
from shared.vehicle_config import Endpoint

mavlink = mavutil.mavlink
SYSTEM_ID = 255
COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
HEARTBEAT_PERIOD_S = 1.0
__all__ = ["GAP_MS", "SETPOINT_PERIOD_S", "MavlinkLink", "mavlink", "mavutil"]
AUTOPILOTS = {
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
    mavlink.MAV_AUTOPILOT_PX4: "PX4",
}

_log = logging.getLogger("rangecover.drone.autopilot")


class MavlinkLink:
    def __init__(
        self,
        endpoint: Endpoint,
        clock: MissionClock,
        on_message: Callable[[Any, int], None] | None = None,
    ) -> None:
        self.clock = clock
        self.on_message = on_message
        try:
            self.conn = mavutil.mavlink_connection(
                endpoint.device,
                baud=endpoint.baud,
                source_system=SYSTEM_ID,
                source_component=COMPONENT_ID,
                autoreconnect=True,
            )
        except OSError as exc:
            raise AutopilotError(endpoint.device, f"cannot connect: {exc}") from None
        self.newest: dict[str, tuple[Any, int]] = {}
        self.heard_ns: int | None = None
        self.autopilot = ""
        self.target = (1, 1)
        self._send_lock = threading.Lock()
        self._waiters: list[tuple[Callable[[Any], bool], queue.SimpleQueue[Any]]] = []
        self._waiters_lock = threading.Lock()
        self._setpoint: Setpoint | None = None
        self.sender: SetpointSender | None = None
        self.sender_failed = False
        """The sender process died (or could not start) while the link was open."""
        self._direct = False
        """Setpoints sent from this process: the connection was re-opened."""
        self.setpoints_ns: list[int] = []
        """Mission times of the setpoints sent (for the benchmark's rate and gaps)."""
        self.gaps: list[tuple[int, float, float | None]] = []
        """Each gap over ``GAP_MS``: (mission ns of the setpoint ending it, its length in
        mission ms, the wall ms the sender waited for a CPU meanwhile, None if unknown)."""
        self.sender_realtime: bool | None = None
        """Whether the sender got its real-time priority (None: not known)."""
        self.sender_report: SenderReport | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # -- start and stop ------------------------------------------------------------------
    def wait_heartbeat(self, timeout_s: float) -> str:
        """The autopilot's first heartbeat: which autopilot ("ArduPilot" or "PX4")."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 0.5))
            if msg is None or msg.type == mavlink.MAV_TYPE_GCS:
                continue
            name = AUTOPILOTS.get(msg.autopilot)
            if name is None:
                raise AutopilotError(
                    "heartbeat", f"autopilot type {msg.autopilot} is neither ArduPilot nor PX4"
                )
            self.autopilot = name
            self.target = (msg.get_srcSystem(), msg.get_srcComponent())
            self.conn.target_system, self.conn.target_component = self.target
            self.heard_ns = self.clock.now_ns()
            return name
        raise AutopilotError("heartbeat", f"none within {timeout_s:g} s (wall)")

    def start(self) -> None:
        """The receiver, the heartbeat and the setpoint sender (after the first heartbeat:
        the sender addresses the autopilot it names, in the MAVLink version it speaks)."""
        for target, name in ((self._receive, "mavlink-rx"), (self._beat, "mavlink-hb")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        self.sender = SetpointSender(self.conn, self.target, self.clock)
        try:
            self.sender.start()
        except SenderError as exc:
            self.sender = None
            self.sender_failed = True
            raise AutopilotError("setpoint sender", str(exc)) from None

    @property
    def sender_ok(self) -> bool:
        """False once the setpoint sender has died (logged once)."""
        if self.sender_failed:
            return False
        if self.sender is not None and self.sender.report is None and not self.sender.alive():
            self.sender_failed = True
            code = self.sender.process.returncode if self.sender.process else None
            _log.error(
                f"setpoint sender died (exit {code}): holding; setpoints sent from the drone"
            )
            return False
        return True

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._close_sender()
        self.conn.close()

    def _close_sender(self) -> None:
        if self.sender is not None and self.sender.report is None:
            report = self.sender.close()
            self.sender_report = report
            self.setpoints_ns[:0] = report.setpoints_ns
            self.gaps[:0] = report.gaps
            self.sender_realtime = report.realtime
            how = (
                "real-time priority (SCHED_RR)"
                if report.realtime
                else "normal priority (real-time refused)"
                if report.realtime is False
                else "an unknown priority (no report)"
            )
            _log.info(
                f"setpoint sender at {how}, in its own process"
                f" ({report.send_errors} send errors, {self.sender.dropped} setpoints dropped)"
            )

    # -- receiving -----------------------------------------------------------------------
    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError) as exc:  # a closed socket, a garbled frame
                _log.warning(f"MAVLink receive: {exc}")
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA" or msg.get_srcSystem() != self.target[0]:
                continue
            now = self.clock.now_ns()
            self.heard_ns = now
            self.newest[kind] = (msg, now)
            if self.on_message is not None:
                self.on_message(msg, now)
            with self._waiters_lock:
                waiters = list(self._waiters)
            for accepts, inbox in waiters:
                if accepts(msg):
                    inbox.put(msg)

    def expect(self, accepts: Callable[[Any], bool]) -> queue.SimpleQueue[Any]:
        """A queue that gets every message ``accepts`` takes, until :meth:`forget`."""
        inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        with self._waiters_lock:
            self._waiters.append((accepts, inbox))
        return inbox

    def forget(self, inbox: queue.SimpleQueue[Any]) -> None:
        with self._waiters_lock:
            self._waiters = [w for w in self._waiters if w[1] is not inbox]

    def request(
        self,
        send: Callable[[], None],
        accepts: Callable[[Any], bool],
        timeout_s: float,
        tries: int = 3,
    ) -> Any:
        """Send, and wait up to ``timeout_s`` of mission time for an answer ``accepts``
        takes (resent ``tries`` times); None if none came."""
        inbox = self.expect(accepts)
        try:
            for _ in range(tries):
                with self._send_lock:
                    send()
                try:
                    return inbox.get(timeout=self.clock.wall_s(timeout_s))
                except queue.Empty:
                    continue
            return None
        finally:
            self.forget(inbox)

    def age_s(self, kind: str) -> float | None:
        """Mission seconds since the newest message of ``kind`` (None: never)."""
        entry = self.newest.get(kind)
        return None if entry is None else (self.clock.now_ns() - entry[1]) / NS_PER_S

    # -- sending -------------------------------------------------------------------------
    def send(self, what: Callable[[Any], None]) -> None:
        """Run ``what(conn.mav)`` under the send lock (one writer at a time)."""
        with self._send_lock:
            what(self.conn.mav)

    def command(self, command: int, *params: float) -> None:
        values = [*params, *[0.0] * (7 - len(params))]
        self.send(lambda mav: mav.command_long_send(*self.target, command, 0, *values))

    def stream(self, setpoint: Setpoint | None) -> None:
        """Stream ``setpoint`` from now on (None: stop streaming). Without a sender
        process (it died, or the connection was re-opened on another descriptor),
        ``setpoint`` is sent once, now."""
        self._setpoint = setpoint
        sender = self.sender
        if sender is not None and sender.report is None and not sender.serves(self.conn):
            _log.warning("MAVLink connection re-opened: setpoints sent from the drone's process")
            self._direct = True
            self._close_sender()
        if sender is not None and self.sender_ok and sender.stream(setpoint):
            return
        if setpoint is not None and (self.sender_failed or self._direct):
            try:
                self._send_velocity(setpoint)
            except OSError as exc:
                _log.warning(f"MAVLink send: {exc}")
            if len(self.setpoints_ns) < 1_000_000:
                self.setpoints_ns.append(self.clock.now_ns())

    def _beat(self) -> None:
        clock = self.clock
        period_ns = round(HEARTBEAT_PERIOD_S * NS_PER_S)
        t_ns = clock.now_ns()
        while clock.wait_until(t_ns, self._stop):
            try:
                self.send(_heartbeat)
            except OSError as exc:
                _log.warning(f"MAVLink send: {exc}")
            t_ns = max(t_ns + period_ns, clock.now_ns())

    def _send_velocity(self, setpoint: Setpoint) -> None:
        target = self.target

        def send(mav: Any) -> None:
            _velocity(mav, target, setpoint)

        self.send(send)


def _heartbeat(mav: Any) -> None:
    mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def _velocity(mav: Any, target: tuple[int, int], s: Setpoint) -> None:
    mav.set_position_target_local_ned_send(
        0,
        *target,
        mavlink.MAV_FRAME_LOCAL_NED,
        POSITION_VELOCITY_YAW_MASK,
        s.north,
        s.east,
        s.down,
        s.v_north,
        s.v_east,
        s.v_down,
        0.0,
        0.0,
        0.0,
        s.yaw,
        s.yaw_rate,
    )
