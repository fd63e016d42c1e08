"""The setpoint stream to the flight controller, from a process of its own.

The drone's threads share one interpreter lock: a drone thread descheduled by the OS
while it holds the lock stops every other thread of the drone, a setpoint sender at a
real-time priority included (measured on a loaded 2-core machine: setpoint gaps of
200-550 ms of mission time while the sender itself had waited 0 ms for a CPU). So the
stream runs in a child process with an interpreter of its own:

- :class:`SetpointSender` (in the drone) starts ``python -m drone.setpoint_sender``
  with a duplicate of the MAVLink connection's descriptor (TCP socket, UDP socket or
  serial port) and two pipes: the drone writes each new setpoint into one
  (:meth:`SetpointSender.stream`, never blocking: a full pipe drops it, counted) and
  reads the child's report from the other when it closes it (:meth:`SetpointSender.
  close`).
- The child sends the newest setpoint every ``SETPOINT_PERIOD_S`` of mission time as a
  ``SET_POSITION_TARGET_LOCAL_NED`` (its own MAVLink encoder, system 255, component
  ``SENDER_COMPONENT_ID``), at SCHED_RR ``SENDER_RT_PRIORITY`` where the OS permits it,
  and notes each gap over ``GAP_MS`` with its wait for a CPU meanwhile (Linux).
- It never outlives the drone: it exits on end-of-file of its setpoint pipe (the drone
  closed it, or died: the kernel closes a dead process's descriptors), and on Linux the
  kernel also kills it when the drone's thread that started it dies
  (``PR_SET_PDEATHSIG``).
- A sender that died is seen by :meth:`SetpointSender.alive`: the drone then treats
  the autopilot link as lost (it holds, drone.vehicles.LinkWatch) and streams the hold
  from its own process (drone.mavlink_link).

Our heartbeat stays in the drone's own process: it says that the drone program is
alive, which the autopilot's GCS failsafe watches.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import errno
import importlib
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drone.frames import Setpoint
from shared.clock import NS_PER_S, MissionClock

SETPOINT_PERIOD_S = 0.05
GAP_MS = 200.0
"""A longer gap between two setpoints (mission time) is noted in the report's ``gaps``."""
SENDER_RT_PRIORITY = 10
"""SCHED_RR priority of the sender process, where the OS permits it (root, CAP_SYS_NICE
or an RLIMIT_RTPRIO). It sleeps between sends: it takes next to no CPU."""
SYSTEM_ID = 255
SENDER_COMPONENT_ID = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER: the drone's own component id."""
POSITION_VELOCITY_YAW_MASK = 448
"""SET_POSITION_TARGET_LOCAL_NED type mask: position, velocity, yaw and yaw rate
(acceleration ignored: bits 6-8)."""
MAV_FRAME_LOCAL_NED = 1
START_TIMEOUT_S = 10.0
"""Wall seconds for the child to say it runs (an interpreter and pymavlink to load)."""
STOP_TIMEOUT_S = 3.0
"""Wall seconds for the child's report once asked to stop; then it is killed."""
MAX_STAMPS = 1_000_000
MAX_GAPS = 10_000

_RECORD = struct.Struct("<B8d")
"""One message to the child: a kind, then the setpoint's eight values (or zeros)."""
_SETPOINT, _NONE = 1, 0
_PR_SET_PDEATHSIG = 1


class SenderError(RuntimeError):
    """The sender process cannot be started on this connection."""


@dataclass
class SenderReport:
    """What the sender process did, read when it stops."""

    setpoints_ns: list[int] = field(default_factory=list)
    """Mission ns of each setpoint sent."""
    gaps: list[tuple[int, float, float | None]] = field(default_factory=list)
    """Each gap over ``GAP_MS``: (mission ns of the setpoint ending it, its length in
    mission ms, the wall ms the sender waited for a CPU meanwhile, None if unknown)."""
    realtime: bool | None = None
    """Whether the sender got its real-time priority (None: unknown)."""
    send_errors: int = 0
    complete: bool = True
    """False when the process died or did not report: the other fields are empty."""


def _descriptor(conn: Any) -> tuple[int, str, list[tuple[str, int]]]:
    """(descriptor, kind, UDP destinations) of a pymavlink connection we can share."""
    port = getattr(conn, "port", None)
    if port is None or not hasattr(port, "fileno"):
        raise SenderError(f"{type(conn).__name__}: no descriptor to send setpoints on")
    fd = port.fileno()
    if isinstance(port, socket.socket):
        if port.type == socket.SOCK_STREAM:
            return fd, "stream", []
        if getattr(conn, "udp_server", False):
            destinations = sorted(getattr(conn, "clients", set()))
        else:
            destinations = [conn.destination_addr]
        if not destinations:
            raise SenderError("UDP: no peer heard yet to send setpoints to")
        return fd, "datagram", [(str(h), int(p)) for h, p in destinations]
    return fd, "file", []


class SetpointSender:
    """The drone's side of the sender process (module doc)."""

    def __init__(self, conn: Any, target: tuple[int, int], clock: MissionClock) -> None:
        self.conn = conn
        self.target = target
        self.clock = clock
        self.process: subprocess.Popen[bytes] | None = None
        self.dropped = 0
        """Setpoints not handed over: the pipe to the sender was full."""
        self.report: SenderReport | None = None
        self.fd: int | None = None
        """The connection's descriptor the process sends on."""
        self._to_child: int | None = None
        self._from_child: int | None = None

    def start(self) -> None:
        fd, kind, destinations = _descriptor(self.conn)
        self.fd = fd
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        os.set_blocking(down_w, False)
        argv = [
            sys.executable,
            "-m",
            "drone.setpoint_sender",
            *("--fd", str(fd), "--kind", kind),
            *("--setpoints", str(down_r), "--report", str(up_w)),
            *("--target", str(self.target[0]), str(self.target[1])),
            *("--dialect", type(self.conn.mav).__module__),
            *("--parent", str(os.getpid())),
            *self.clock.to_argv(),
        ]
        for host, port in destinations:
            argv += ["--to", f"{host}:{port}"]
        try:
            self.process = subprocess.Popen(
                argv, pass_fds=(fd, down_r, up_w), stdin=subprocess.DEVNULL, close_fds=True
            )
        except OSError as exc:
            for end in (down_r, down_w, up_r, up_w):
                os.close(end)
            raise SenderError(f"cannot start the setpoint sender: {exc}") from None
        os.close(down_r)
        os.close(up_w)
        self._to_child, self._from_child = down_w, up_r
        ready = _read_line(up_r, time.monotonic() + START_TIMEOUT_S)
        if ready != b"ready\n":
            self.close()
            raise SenderError(f"the setpoint sender did not start (it said {ready!r})")

    def serves(self, conn: Any) -> bool:
        """Whether the process sends on ``conn``'s descriptor (pymavlink re-opens a TCP
        link that the autopilot closed, on a new one)."""
        port = getattr(conn, "port", None)
        try:
            return port is not None and port.fileno() == self.fd
        except (OSError, ValueError):
            return False

    def alive(self) -> bool:
        """False once the process has exited (it only exits when told, or when killed)."""
        return self.process is not None and self.process.poll() is None

    def stream(self, setpoint: Setpoint | None) -> bool:
        """Stream ``setpoint`` from now on (None: stop streaming); False when the sender
        cannot take it (dead, or its pipe is full: counted in ``dropped``)."""
        if self._to_child is None or not self.alive():
            return False
        if setpoint is None:
            record = _RECORD.pack(_NONE, *([0.0] * 8))
        else:
            s = setpoint
            values = (s.north, s.east, s.down, s.v_north, s.v_east, s.v_down, s.yaw, s.yaw_rate)
            record = _RECORD.pack(_SETPOINT, *values)
        try:
            os.write(self._to_child, record)  # <= PIPE_BUF: whole, or not at all
        except BlockingIOError:
            self.dropped += 1
            return False
        except OSError:  # the child is gone (EPIPE)
            return False
        return True

    def close(self) -> SenderReport:
        """Stop the process (end-of-file on its pipe) and read its report."""
        if self.report is not None:
            return self.report
        report = SenderReport(complete=False)
        if self._to_child is not None:
            os.close(self._to_child)
            self._to_child = None
        if self._from_child is not None:
            text = _read_all(self._from_child, time.monotonic() + STOP_TIMEOUT_S)
            os.close(self._from_child)
            self._from_child = None
            report = _parse_report(text) or report
        if self.process is not None:
            try:
                self.process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.report = report
        return report


def _read_line(fd: int, deadline: float) -> bytes:
    out = b""
    while not out.endswith(b"\n") and (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            break
        chunk = os.read(fd, 1)
        if not chunk:
            break
        out += chunk
    return out


def _read_all(fd: int, deadline: float) -> bytes:
    chunks = []
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([fd], [], [], left)
        if not ready:
            break
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks)


def _parse_report(text: bytes) -> SenderReport | None:
    try:
        raw = json.loads(text)
        return SenderReport(
            setpoints_ns=[int(t) for t in raw["setpoints_ns"]],
            gaps=[(int(t), float(ms), None if q is None else float(q)) for t, ms, q in raw["gaps"]],
            realtime=raw["realtime"],
            send_errors=int(raw["send_errors"]),
        )
    except (ValueError, KeyError, TypeError):
        return None


# -- the child process -------------------------------------------------------------------
class _Out:
    """A file-like ``write`` onto the shared descriptor, each frame whole."""

    def __init__(self, fd: int, kind: str, destinations: list[tuple[str, int]]) -> None:
        self.fd = fd
        self.kind = kind
        self.destinations = destinations
        self.sock: socket.socket | None = None if kind == "file" else socket.socket(fileno=fd)

    def write(self, buf: bytes) -> None:
        if self.sock is not None and self.kind == "datagram":
            for address in self.destinations:
                self.sock.sendto(buf, address)
            return
        view = memoryview(buf)
        deadline = time.monotonic() + 0.1
        while view:
            try:
                sent = self.sock.send(view) if self.sock is not None else os.write(self.fd, view)
            except BlockingIOError:  # the descriptor is shared, and non-blocking
                sent = 0
            view = view[sent:]
            if view:
                if time.monotonic() > deadline:
                    raise OSError(errno.EAGAIN, "the link took no data for 0.1 s")
                select.select([], [self.fd], [], 0.01)


def _die_with_parent(parent: int) -> None:
    """Have the kernel kill us when the drone dies (Linux); exit if it already has."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: the end-of-file of the setpoint pipe ends us
    if os.getppid() != parent:
        raise SystemExit(0)


def _realtime(priority: int) -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except (AttributeError, OSError):
        return False
    return True


class _RunQueueWait:
    """The process's total wait for a CPU so far, in wall ms (Linux:
    /proc/self/schedstat, its second field); None elsewhere."""

    def __init__(self) -> None:
        try:
            self._fd: int | None = os.open("/proc/self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None

    def __call__(self) -> float | None:
        if self._fd is None:
            return None
        try:
            return int(os.pread(self._fd, 128, 0).split()[1]) / 1e6
        except (OSError, IndexError, ValueError):
            return None


class _Stream:
    """The child's loop: read setpoints, send the newest on the mission-time grid."""

    def __init__(
        self, setpoints: int, clock: MissionClock, send: Callable[[tuple[float, ...]], None]
    ) -> None:
        self.setpoints = setpoints
        self.clock = clock
        self.send = send
        self.current: tuple[float, ...] | None = None
        self.pending = b""
        self.stamps: list[int] = []
        self.gaps: list[tuple[int, float, float | None]] = []
        self.errors = 0

    def _take(self) -> bool:
        """Read what the drone wrote; False at end-of-file (stop)."""
        try:
            chunk = os.read(self.setpoints, 65536)
        except BlockingIOError:
            return True
        if not chunk:
            return False
        data = self.pending + chunk
        whole = len(data) - len(data) % _RECORD.size
        for offset in range(0, whole, _RECORD.size):
            kind, *values = _RECORD.unpack_from(data, offset)
            self.current = tuple(values) if kind == _SETPOINT else None
        self.pending = data[whole:]
        return True

    def run(self) -> None:
        clock = self.clock
        period_ns = round(SETPOINT_PERIOD_S * NS_PER_S)
        gap_ns = round(GAP_MS * 1e6)
        waited = _RunQueueWait()
        t_ns = clock.now_ns()
        last: tuple[int, float | None] | None = None
        while True:
            left = clock.monotonic_ns_at(t_ns) - time.monotonic_ns()
            ready, _, _ = select.select([self.setpoints], [], [], max(0.0, left / NS_PER_S))
            if ready and not self._take():
                return
            if ready and left > 0:
                continue
            now = clock.now_ns()
            if now - t_ns > period_ns:  # late by more than a period: back on the grid
                t_ns += (now - t_ns) // period_ns * period_ns
            t_ns += period_ns
            if self.current is None:
                continue
            try:
                self.send(self.current)
            except OSError as exc:
                self.errors += 1
                if self.errors in (1, 10, 100, 1000):
                    print(f"setpoint sender: send failed ({self.errors}x): {exc}", file=sys.stderr)
                continue
            wait_ms = waited()
            if last is not None and now - last[0] > gap_ns and len(self.gaps) < MAX_GAPS:
                queued = None if wait_ms is None or last[1] is None else wait_ms - last[1]
                self.gaps.append((now, (now - last[0]) / 1e6, queued))
            last = (now, wait_ms)
            if len(self.stamps) < MAX_STAMPS:
                self.stamps.append(now)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drone.setpoint_sender")
    parser.add_argument("--fd", type=int, required=True)
    parser.add_argument("--kind", choices=("stream", "datagram", "file"), required=True)
    parser.add_argument("--setpoints", type=int, required=True)
    parser.add_argument("--report", type=int, required=True)
    parser.add_argument("--target", type=int, nargs=2, required=True)
    parser.add_argument("--dialect", required=True)
    parser.add_argument("--parent", type=int, required=True)
    parser.add_argument("--to", action="append", default=[])
    parser.add_argument("--epoch-ns", type=int, required=True)
    parser.add_argument("--time-scale", type=float, required=True)
    args = parser.parse_args(argv)
    _die_with_parent(args.parent)
    for number in (signal.SIGINT, signal.SIGTERM):
        # A Ctrl-C or a stop sent to the drone's process group: the drone stops us (end
        # of file) once it has stopped, and reads our report.
        signal.signal(number, signal.SIG_IGN)
    dialect = importlib.import_module(args.dialect)
    destinations = [(h, int(p)) for h, _, p in (to.rpartition(":") for to in args.to)]
    out = _Out(args.fd, args.kind, destinations)
    mav = dialect.MAVLink(out, srcSystem=SYSTEM_ID, srcComponent=SENDER_COMPONENT_ID)
    system, component = args.target

    def send(s: tuple[float, ...]) -> None:
        n, e, d, vn, ve, vd, yaw, yaw_rate = s
        mav.set_position_target_local_ned_send(
            0, system, component, MAV_FRAME_LOCAL_NED, POSITION_VELOCITY_YAW_MASK,
            n, e, d, vn, ve, vd, 0.0, 0.0, 0.0, yaw, yaw_rate,
        )  # fmt: skip

    realtime = _realtime(SENDER_RT_PRIORITY)
    os.set_blocking(args.setpoints, False)
    os.write(args.report, b"ready\n")
    stream = _Stream(args.setpoints, MissionClock(args.epoch_ns, args.time_scale), send)
    stream.run()
    report = {
        "setpoints_ns": stream.stamps,
        "gaps": stream.gaps,
        "realtime": realtime,
        "send_errors": stream.errors,
    }
    data = json.dumps(report).encode()
    with contextlib.suppress(OSError):  # the drone is gone: nobody to report to
        while data:
            data = data[os.write(args.report, data) :]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
