"""The MAVLink connection to a flight controller: one receiver thread, one sender thread.

- The receiver keeps the newest message of each type (with its receipt time on the
  mission clock), hands the autopilot's telemetry to ``on_message`` (the drone
  republishes it on Zenoh) and wakes whoever waits for an answer (:meth:`MavlinkLink.
  expect`): command acks, parameter values, the fence protocol.
- The sender streams the current setpoint every ``SETPOINT_PERIOD_S`` and our heartbeat
  every ``HEARTBEAT_PERIOD_S``, both of mission time: the autopilot runs at the same
  speed-up as the mission (SITL), so its failsafe timers count the same seconds. It runs
  at a real-time priority where the OS permits (``SENDER_RT_PRIORITY``), and notes each
  gap in the stream over ``GAP_MS`` with how long it waited for a CPU (Linux).

We are system 255 (ArduPilot's ``SYSID_MYGCS``): our heartbeat is what its GCS failsafe
watches; component 191, an onboard computer.
"""

from __future__ import annotations

import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from drone.frames import Setpoint
from drone.vehicles import AutopilotError
from shared.clock import NS_PER_S, MissionClock
from shared.vehicle_config import Endpoint

mavlink = mavutil.mavlink
SYSTEM_ID = 255
COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
SETPOINT_PERIOD_S = 0.05
HEARTBEAT_PERIOD_S = 1.0
GAP_MS = 200.0
"""A longer gap between two setpoints (mission time) is noted in ``MavlinkLink.gaps``."""
SENDER_RT_PRIORITY = 10
"""SCHED_RR priority of the sender thread, where the OS permits it (root, CAP_SYS_NICE or
an RLIMIT_RTPRIO): on a 2-core machine at load 5-7, the sender's wake-ups late by more
than 10 ms (wall) were, by the thread's own scheduler statistics, waits for a CPU that
other processes held. The thread sleeps between sends: it takes next to no CPU."""
POSITION_VELOCITY_YAW_MASK = 448
"""SET_POSITION_TARGET_LOCAL_NED type mask: position, velocity, yaw and yaw rate
(acceleration ignored: bits 6-8)."""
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
        self.setpoints_ns: list[int] = []
        """Mission times of the setpoints sent (for the benchmark's rate and gaps)."""
        self.gaps: list[tuple[int, float, float | None]] = []
        """Each gap over ``GAP_MS``: (mission ns of the setpoint ending it, its length in
        mission ms, the wall ms the sender waited for a CPU meanwhile, None if unknown)."""
        self.sender_realtime: bool | None = None
        """Whether the sender got its real-time priority (None: not started)."""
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
        for target, name in ((self._receive, "mavlink-rx"), (self._send, "mavlink-tx")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.conn.close()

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
        """Stream ``setpoint`` from now on (None: stop streaming)."""
        self._setpoint = setpoint

    def _send(self) -> None:
        self.sender_realtime = _realtime(SENDER_RT_PRIORITY)
        period_ns = round(SETPOINT_PERIOD_S * NS_PER_S)
        gap_ns = round(GAP_MS * 1e6)
        beat_every = round(HEARTBEAT_PERIOD_S / SETPOINT_PERIOD_S)
        clock = self.clock
        t_ns = clock.now_ns()
        index = 0
        last: tuple[int, float | None] | None = None
        """The newest setpoint's mission ns, and the sender's CPU wait by then."""
        with _RunQueueWait() as waited:
            while clock.wait_until(t_ns, self._stop):
                now = clock.now_ns()
                if now - t_ns > period_ns:  # late by more than a period: back on the grid
                    t_ns += (now - t_ns) // period_ns * period_ns
                try:
                    if index % beat_every == 0:
                        self.send(_heartbeat)
                    setpoint = self._setpoint
                    if setpoint is not None:
                        self._send_velocity(setpoint)
                        wait_ms = waited()
                        if last is not None and now - last[0] > gap_ns:
                            self._note_gap(now, last, wait_ms)
                        last = (now, wait_ms)
                        if len(self.setpoints_ns) < 1_000_000:
                            self.setpoints_ns.append(now)
                except OSError as exc:
                    _log.warning(f"MAVLink send: {exc}")
                index += 1
                t_ns += period_ns

    def _note_gap(self, now: int, last: tuple[int, float | None], wait_ms: float | None) -> None:
        if len(self.gaps) < 10_000:
            queued = None if wait_ms is None or last[1] is None else wait_ms - last[1]
            self.gaps.append((now, (now - last[0]) / 1e6, queued))

    def _send_velocity(self, setpoint: Setpoint) -> None:
        target = self.target

        def send(mav: Any) -> None:
            _velocity(mav, target, setpoint)

        self.send(send)


def _realtime(priority: int) -> bool:
    """Put the calling thread on SCHED_RR at ``priority``; False (logged) where the OS
    refuses it (an unprivileged user) or has no such policy."""
    try:
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_RR, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        _log.info(f"setpoint sender at normal priority (real-time refused: {exc})")
        return False
    _log.info(f"setpoint sender at real-time priority (SCHED_RR {priority})")
    return True


class _RunQueueWait:
    """The calling thread's total wait for a CPU so far, in wall ms (Linux:
    /proc/thread-self/schedstat, its second field); None elsewhere."""

    def __enter__(self) -> Callable[[], float | None]:
        try:
            self._fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None
        return self.read

    def read(self) -> float | None:
        if self._fd is None:
            return None
        try:
            return int(os.pread(self._fd, 128, 0).split()[1]) / 1e6
        except (OSError, IndexError, ValueError):
            return None

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)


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
