"""Network namespaces for the multi-host tests, always deleted; and a state watcher.

:class:`Netns` makes one namespace per device (by default ``rc<pid>-gs``, ``rc<pid>-drone``
and one per beacon group, ``rc<pid>-bcn1``, ``rc<pid>-bcn2``) plus a bridge namespace
``rc<pid>-br`` holding a bridge and one veth per device; the device end (``eth0``) moves
straight into the device's namespace, so nothing is ever created, changed or addressed in
the host's own namespace. Addresses
``10.203.<n>.<i>/24`` exist only inside those namespaces. :meth:`Netns.close` kills the
processes it started (each in its own process group) and deletes every namespace.

``python -m tests.netns_harness watch --mission M --connect EP`` (run inside a namespace
with ``ip netns exec``; any Zenoh flags) prints every DroneState of drone ``d1`` as one
JSON line on stdout, so a test in the host namespace can follow the mission live.
``… intrude …`` is a misbehaving device for the secure profile's tests (see ``_intrude``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from shared import keys
from shared.messages import RssiSample, encode
from shared.session import LOSSY_LINK as SESSION_LOSSY_LINK
from shared.session import (
    RECONNECT_RETRY,
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options_from_args,
)
from tests.mission_harness import ROOT, kill_group

DEVICES = ("gs", "drone", "bcn1", "bcn2")
# Lease, blocking wait and reconnect for a lossy link (deploy/README.md), on every end.
LOSSY_LINK = [
    *ZenohOptions(extra=dict(SESSION_LOSSY_LINK)).to_argv(),
    "--zenoh-set",
    "scouting/multicast/enabled=false",
]
CLIENT_RETRY = ZenohOptions(extra={"connect/retry": RECONNECT_RETRY}).to_argv()


def unavailable() -> str | None:
    """Why namespaces cannot be made here, or None."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "the 'ip' command (iproute2) is missing"
    return None


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


class Netns:
    """The namespaces of one test, the bridge between them, and the processes in them."""

    def __init__(
        self, tmp_path: Path, tag: str | None = None, devices: Sequence[str] = DEVICES
    ) -> None:
        self.tmp_path = tmp_path
        self.tag = tag or f"rc{os.getpid()}"
        self.subnet = 20 + os.getpid() % 200
        self.bridge = f"{self.tag}-br"
        self.names = {d: f"{self.tag}-{d}" for d in devices}
        self.addresses = {d: f"10.203.{self.subnet}.{i + 1}" for i, d in enumerate(devices)}
        self.processes: list[subprocess.Popen[bytes]] = []
        self.made: list[str] = []

    def open(self) -> None:
        for ns in (self.bridge, *self.names.values()):
            _ip("netns", "add", ns)
            self.made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", self.bridge, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.bridge, "link", "set", "br0", "up")
        for device, ns in self.names.items():
            port = self.veth(device)
            _ip("-n", self.bridge, "link", "add", port, "type", "veth", "peer", "eth0", "netns", ns)
            _ip("-n", self.bridge, "link", "set", port, "master", "br0")
            _ip("-n", self.bridge, "link", "set", port, "up")
            _ip("-n", ns, "addr", "add", f"{self.addresses[device]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    @staticmethod
    def veth(device: str) -> str:
        """The bridge-side end of ``device``'s link (in the bridge namespace)."""
        return f"v-{device}"

    def link(self, device: str, up: bool) -> None:
        """Cut or restore ``device``'s link (its port on the bridge)."""
        _ip("-n", self.bridge, "link", "set", self.veth(device), "up" if up else "down")

    def spawn(
        self, device: str, module: str, args: Sequence[str], *, name: str, stdout_pipe: bool = False
    ) -> subprocess.Popen[bytes]:
        argv = ["ip", "netns", "exec", self.names[device], sys.executable, "-m", module, *args]
        log = open(self.tmp_path / f"{name}.log", "wb")  # noqa: SIM115
        process = subprocess.Popen(
            argv,
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if stdout_pipe else log,
            stderr=log,
            start_new_session=True,  # ip netns exec execs the program: one group each
        )
        log.close()
        self.processes.append(process)
        return process

    def log(self, name: str) -> str:
        return (self.tmp_path / f"{name}.log").read_text(errors="replace")

    def stop(self, process: subprocess.Popen[bytes]) -> None:
        kill_group(process)

    def stop_all(self, last: subprocess.Popen[bytes]) -> None:
        """Stop every process, ``last`` (the recorder) after all the others."""
        for process in self.processes:
            if process is not last:
                self.stop(process)
        self.stop(last)

    def close(self) -> None:
        for process in reversed(self.processes):
            kill_group(process)
            if process.stdout is not None:
                process.stdout.close()
        for ns in self.made:
            with contextlib.suppress(RuntimeError):
                _ip("netns", "del", ns)
        self.made.clear()


class LineReader:
    """The stdout lines of a child, collected by a thread (never blocks the test)."""

    def __init__(self, process: subprocess.Popen[bytes]) -> None:
        self.lines: list[str] = []
        self._lock = threading.Lock()
        assert process.stdout is not None
        self._stream = process.stdout
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        for raw in self._stream:
            with self._lock:
                self.lines.append(raw.decode(errors="replace").rstrip("\n"))

    def snapshot(self) -> list[str]:
        with self._lock:
            return list(self.lines)


def _options(args: argparse.Namespace) -> ZenohOptions:
    options = zenoh_options_from_args(args)
    if options.config_file is None and options.mode is None:
        options = dataclasses.replace(options, mode="client")
    return options


def _watch(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.netns_harness watch")
    parser.add_argument("--mission", required=True)
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(_options(args)) as session:
        sub = session.declare_subscriber(
            keys.drone_state(args.mission, "d1"), zenoh.handlers.FifoChannel(1 << 14)
        )
        while not stop.is_set():
            sample = sub.try_recv()
            if sample is None:
                stop.wait(0.01)
                continue
            sys.stdout.write(sample.payload.to_bytes().decode() + "\n")
            sys.stdout.flush()
        sub.undeclare()
    return 0


INTRUDER_MARK = -1.25
"""The RSSI value of every forged sample, so that a recording shows whether one got in."""


def _intrude(argv: Sequence[str]) -> int:
    """A device with a valid beacon certificate that misbehaves: it puts forged RSSI on
    another beacon's key and asks the drone to abort; and a device whose certificate is
    of another CA tries to connect. Prints one JSON line of what it did and got."""
    parser = argparse.ArgumentParser(prog="python -m tests.netns_harness intrude")
    parser.add_argument("--mission", required=True)
    parser.add_argument("--as-beacon", required=True, help="whose certificate the config holds")
    parser.add_argument("--victim", required=True, help="beacon whose RSSI is forged")
    parser.add_argument("--rogue-config", type=Path, required=True)
    parser.add_argument("--count", type=int, default=500)
    parser.add_argument("--period-s", type=float, default=0.01)
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    done: dict[str, object] = {}
    try:
        with zenoh.open(zenoh.Config.from_file(str(args.rogue_config))):
            done["rogue_connected"] = True
    except zenoh.ZError:
        done["rogue_connected"] = False
    with open_session(_options(args)) as session:
        # Allowed, as a positive control that the session works: the drone's true pose.
        heard: list[None] = []
        truth = session.declare_subscriber(
            keys.truth_drone(args.mission, "d1"), lambda _: heard.append(None)
        )
        victim = keys.beacon_rssi(args.mission, args.victim)
        replies = 0
        for i in range(args.count):
            forged = RssiSample(beacon=args.victim, seq=i, stamp_ns=0, rssi_dbm=INTRUDER_MARK)
            session.put(victim, encode(forged))
            if i % 50 == 0:
                abort = b'{"command": "abort"}'
                query = keys.drone_cmd(args.mission, "d1")
                replies += sum(1 for r in session.get(query, payload=abort, timeout=0.5) if r.ok)
            time.sleep(args.period_s)
        truth.undeclare()
        done.update(
            forged=args.count, aborts=args.count // 50 + 1, replies=replies, heard_truth=len(heard)
        )
    sys.stdout.write(json.dumps(done) + "\n")
    return 0


if __name__ == "__main__":
    commands = {"watch": _watch, "intrude": _intrude}
    if len(sys.argv) > 1 and sys.argv[1] in commands:
        raise SystemExit(commands[sys.argv[1]](sys.argv[2:]))
    raise SystemExit("usage: python -m tests.netns_harness watch|intrude …")
