"""ArduCopter SITL (ArduPilot's own flight code with its simulated physics) as a child
process, for ``run --vehicle sitl`` and the tests.

The binary comes from ``RANGECOVER_SITL`` (build it from ArduPilot: ``./waf configure
--board sitl && ./waf copter``, then ``build/sitl/bin/arducopter``); its default
parameters from ``RANGECOVER_SITL_PARAMS`` or ``copter.parm`` beside the binary
(ArduPilot's ``Tools/autotest/default_params/copter.parm``). Each run starts in a fresh
temporary directory (SITL writes ``eeprom.bin``, ``logs/`` and ``terrain/`` where it
runs, and an old ``eeprom.bin`` would carry parameters over) with an instance number
``-I N`` of its own: MAVLink on TCP ``5760 + 10·N`` (ours), and ``5762 + 10·N``,
``5763 + 10·N`` for a ground station such as MAVProxy or QGroundControl alongside.
The speed-up is the mission's time scale, so the autopilot's clock and timers run with
the mission clock.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from drone.frames import Geodetic, yaw_of_heading
from shared.errors import RangecoverError

SITL_ENV = "RANGECOVER_SITL"
PARAMS_ENV = "RANGECOVER_SITL_PARAMS"
HOW_TO_BUILD = (
    f"set {SITL_ENV} to an ArduCopter SITL binary built from ArduPilot"
    " (./waf configure --board sitl && ./waf copter)"
)
HOME = Geodetic(35.0, 149.0, 584.0)
"""Where the simulated vehicle starts (lat, lon in degrees, m above sea level)."""
BASE_PORT = 5760
GCS_PORT_OFFSET = 2
INSTANCES = 100
START_TIMEOUT_S = 10.0


class SitlError(RangecoverError):
    def __init__(self, reason: str) -> None:
        super().__init__(f"SITL: {reason}")


@dataclass(frozen=True)
class SitlPaths:
    binary: Path
    params: Path


def sitl_paths(environ: dict[str, str] | None = None) -> SitlPaths | None:
    """The SITL binary and its parameters from the environment (None: not set)."""
    env = os.environ if environ is None else environ
    binary = env.get(SITL_ENV)
    if not binary:
        return None
    path = Path(binary)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise SitlError(f"{SITL_ENV}={binary}: not an executable file")
    params = Path(env.get(PARAMS_ENV) or path.with_name("copter.parm"))
    if not params.is_file():
        raise SitlError(f"no default parameters at {params} (set {PARAMS_ENV})")
    return SitlPaths(path, params)


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(first: int = 0) -> int:
    """An instance number whose three TCP ports are free."""
    for n in range(first, INSTANCES):
        ports = [BASE_PORT + 10 * n + k for k in (0, GCS_PORT_OFFSET, GCS_PORT_OFFSET + 1)]
        if all(_port_free(p) for p in ports):
            return n
    raise SitlError(f"no free instance among -I 0..{INSTANCES - 1}")


class Sitl:
    """A running SITL; ``connection`` is ours, ``gcs_port`` for a ground station."""

    def __init__(self, process: subprocess.Popen[bytes], workdir: Path, instance: int) -> None:
        self.process = process
        self.workdir = workdir
        self.instance = instance
        self.port = BASE_PORT + 10 * instance
        self.gcs_port = self.port + GCS_PORT_OFFSET
        self.connection = f"tcp:127.0.0.1:{self.port}"

    def alive(self) -> bool:
        return self.process.poll() is None

    def log_tail(self, lines: int = 10) -> str:
        text = (self.workdir / "sitl.log").read_text(encoding="utf-8", errors="replace")
        return "\n".join(text.splitlines()[-lines:])


@contextlib.contextmanager
def running_sitl(
    paths: SitlPaths,
    speedup: float,
    heading_rad: float,
    *,
    instance: int | None = None,
    keep_dir: Path | None = None,
) -> Iterator[Sitl]:
    """SITL at ``speedup`` (its vehicle facing the mission heading ``heading_rad``), in a
    fresh directory; stopped (SIGTERM, then SIGKILL) and its directory removed (or, with
    ``keep_dir``, its log copied there) when the block ends."""
    if not (math.isfinite(speedup) and speedup > 0):
        raise SitlError(f"speed-up {speedup}: must be > 0")
    n = free_instance() if instance is None else instance
    workdir = Path(tempfile.mkdtemp(prefix=f"rangecover-sitl-{n}-"))
    yaw = math.degrees(yaw_of_heading(heading_rad)) % 360.0
    home = f"{HOME.lat_deg},{HOME.lon_deg},{HOME.alt_m:g},{yaw:.1f}"
    argv = [
        str(paths.binary.resolve()),
        "--model",
        "+",
        "--speedup",
        f"{speedup:g}",
        "--defaults",
        str(paths.params.resolve()),
        "-I",
        str(n),
        "--home",
        home,
    ]
    log = open(workdir / "sitl.log", "wb")  # noqa: SIM115 - closed below
    try:
        process = subprocess.Popen(
            argv, cwd=workdir, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT
        )
    except OSError as exc:
        log.close()
        shutil.rmtree(workdir, ignore_errors=True)
        raise SitlError(f"cannot start {paths.binary}: {exc}") from None
    sitl = Sitl(process, workdir, n)
    try:
        _wait_listening(sitl)
        yield sitl
    finally:
        process.terminate()
        try:
            process.wait(3.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.close()
        if keep_dir is not None:
            with contextlib.suppress(OSError):
                shutil.copy(workdir / "sitl.log", keep_dir / "sitl.log")
        shutil.rmtree(workdir, ignore_errors=True)


def _wait_listening(sitl: Sitl) -> None:
    """Until SITL accepts a TCP connection on its MAVLink port (not connecting: SITL
    serves one client on that port)."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if not sitl.alive():
            raise SitlError(f"exited with code {sitl.process.returncode}:\n{sitl.log_tail()}")
        if not _port_free(sitl.port):
            return
        time.sleep(0.02)
    raise SitlError(f"not listening on port {sitl.port} after {START_TIMEOUT_S:g} s")


def sitl_of_flag(vehicle: str) -> SitlPaths | None:
    """``run --vehicle``: ``sitl`` (the paths from the environment) or ``unicycle``."""
    if vehicle == "unicycle":
        return None
    if vehicle != "sitl":
        raise SitlError(f"--vehicle = {vehicle!r}: must be unicycle or sitl")
    paths = sitl_paths()
    if paths is None:
        raise SitlError(f"--vehicle = sitl: {HOW_TO_BUILD}")
    return paths
