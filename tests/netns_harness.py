"""Network namespaces for the multi-host tests, always deleted; and a state watcher.

:class:`Netns` makes one namespace per device (by default ``rc<pid>-gs``, ``rc<pid>-drone``
and one per beacon group, ``rc<pid>-bcn1``, ``rc<pid>-bcn2``) plus a bridge namespace ``rc<pid>-br`` holding a bridge and one veth per
device; the device end (``eth0``) moves straight into the device's namespace, so nothing
is ever created, changed or addressed in the host's own namespace. Addresses
``10.203.<n>.<i>/24`` exist only inside those namespaces. :meth:`Netns.close` kills the
processes it started (each in its own process group) and deletes every namespace.

``python -m tests.netns_harness watch --mission M --connect EP`` (run inside a namespace
with ``ip netns exec``) prints every DroneState of drone ``d1`` as one JSON line on
stdout, so a test in the host namespace can follow the mission live.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from tests.mission_harness import ROOT, kill_group

DEVICES = ("gs", "drone", "bcn1", "bcn2")
# Lease and reconnect for a lossy link (deploy/README.md), on both ends.
LOSSY_LINK = [
    "--zenoh-set",
    "transport/link/tx/lease=3000",
    "--zenoh-set",
    "transport/link/tx/keep_alive=4",
    "--zenoh-set",
    "scouting/multicast/enabled=false",
]
CLIENT_RETRY = [
    "--zenoh-set",
    'connect/retry={"period_init_ms": 200, "period_max_ms": 500, "period_increase_factor": 1.5}',
]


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


def _watch(argv: Sequence[str]) -> int:
    import zenoh

    from shared import keys
    from shared.session import ZenohOptions, open_session

    parser = argparse.ArgumentParser(prog="python -m tests.netns_harness watch")
    parser.add_argument("--mission", required=True)
    parser.add_argument("--connect", required=True)
    args = parser.parse_args(argv)
    stop = threading.Event()
    import signal

    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    options = ZenohOptions(mode="client", connect=(args.connect,))
    with open_session(options) as session:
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


if __name__ == "__main__":
    if sys.argv[1:2] == ["watch"]:
        raise SystemExit(_watch(sys.argv[2:]))
    raise SystemExit("usage: python -m tests.netns_harness watch --mission M --connect EP")
