"""The drone's memory under made-up beacon ids (``python -m bench strangers``).

A drone and four beacons (separate processes, loopback Zenoh, time scale 10: the drone's
60 s output cache holds 6 000 states and estimates) fly a mission while a stranger's
session on the same port puts well-formed RSSI samples of 10 000 made-up ids, 500 every
50 ms: first without liveliness tokens (they must never join), then with a token for
each of 10 000 more made-up ids (at most ``[drone] max_beacons`` = 2 000 of them may join:
the worst an open network can do). Printed: the drone's resident memory (VmRSS) at the
start, its median over the phase, its peak and at the end of each phase, and every
``--every-s`` through it; the
drone's counts of what it refused, and the depths its output caches ended with
(shared.cached: bounded in bytes, so the 2 000 members' estimates keep fewer samples).
``--phase-s`` sets how long each phase floods (default 30 s); ``--tokens-only`` runs the
second phase only.

Measured on two cores, ``--tokens-only --phase-s 600 --every-s 30``: start 89 MB, median
217, peak 223, end 223 (217–223 MB from 300 s on); ``--phase-s 240 --every-s 20``: median
217, peak 221 (199 and 207 without the heap's top pad and trim threshold, drone.heap). The
static fit refits 64 beacons at a time
(``StaticFitConfig.refit_chunk``): the core alone with 2 000 members heard once a second
peaked at 161 MB by 300 s, against 249 MB refitting them all in one batch (their
Jacobians and segment covariances held at once). Before the intake's bounds
(Zenoh's RSSI channel of 65 536 samples held 0.9 GB of its receive buffers in a drone
slowed by tracemalloc) the 240 s run gave start 138 MB, a median of 304, peak 412, end
401.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

from shared import keys
from shared.clock import MissionClock
from shared.messages import RssiSample, encode
from shared.session import (
    ZenohOptions,
    free_loopback_port,
    loopback_endpoint,
    open_session,
    undeclared,
)

ROOT = Path(__file__).resolve().parent.parent
IDS = 10_000
PER_ROUND = 500
ROUND_S = 0.05
PHASE_S = 30.0
TIME_SCALE = 10.0
SCENARIO = """
[mission]
name = "strangers"
duration_s = 100000.0
seed = 1
dt_s = 0.1
[drone]
start = [0.0, 0.0]
[radio]
rate_hz = 10.0
[targets]
count = 4
area = [0.0, 0.0, 6.0, 6.0]
"""


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _phase(
    session: zenoh.Session,
    clock: MissionClock,
    drone_pid: int,
    mission: str,
    prefix: str,
    phase_s: float,
) -> list[float]:
    """RSS samples (MB), one a second, while the stranger floods ids ``<prefix>NNNNN``
    for ``phase_s`` (holding a liveliness token for each when ``prefix`` is ``y``)."""
    with contextlib.ExitStack() as stack:
        if prefix == "y":
            for n in range(IDS):
                token = session.liveliness().declare_token(
                    keys.alive(mission, "beacon", f"{prefix}{n:05d}")
                )
                stack.enter_context(undeclared(token))
        rss = [_rss_mb(drone_pid)]
        seq = 0
        next_rss = time.monotonic() + 1.0
        end = time.monotonic() + phase_s
        while time.monotonic() < end:
            stamp = max(0, clock.now_ns())
            for n in range(PER_ROUND):
                ident = f"{prefix}{(seq * PER_ROUND + n) % IDS:05d}"
                sample = RssiSample(beacon=ident, seq=seq, stamp_ns=stamp, rssi_dbm=-60.0)
                session.put(keys.beacon_rssi(mission, ident), encode(sample))
            seq += 1
            time.sleep(ROUND_S)
            if time.monotonic() >= next_rss:
                rss.append(_rss_mb(drone_pid))
                next_rss += 1.0
    return rss


def _spawn(folder: Path, clock: MissionClock, endpoint: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", *args, *clock.to_argv(), "--connect", endpoint],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=open(folder / f"{args[0]}.log", "w"),
        text=True,
        start_new_session=True,
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench strangers")
    parser.add_argument("--phase-s", type=float, default=PHASE_S, help="flood per phase")
    parser.add_argument("--every-s", type=int, default=5, help="memory printed every")
    parser.add_argument(
        "--tokens-only", action="store_true", help="only the phase of ids with tokens"
    )
    args = parser.parse_args(argv or [])
    if args.phase_s <= 0 or args.every_s < 1:
        parser.error("--phase-s must be > 0 and --every-s >= 1")
    endpoint = loopback_endpoint(free_loopback_port())
    clock = MissionClock.starting_in(2.0, TIME_SCALE)
    with tempfile.TemporaryDirectory(prefix="bench-strangers-") as tmp:
        folder = Path(tmp)
        scenario = folder / "s.toml"
        scenario.write_text(SCENARIO, encoding="utf-8")
        with open_session(ZenohOptions(listen=(endpoint,))) as session:
            drone = _spawn(
                folder, clock, endpoint, "drone", "--scenario", str(scenario), "--autostart"
            )
            beacons = _spawn(
                folder, clock, endpoint, "beacon", "--scenario", str(scenario), "--all"
            )
            try:
                time.sleep(4.0)
                print(f"{'phase':<34} {'RSS start MB':>12} {'median':>6} {'peak':>6} {'end':>6}")
                phases = [(f"{IDS} ids, no token", "x"), (f"{IDS} ids, each with a token", "y")]
                for name, prefix in phases[1:] if args.tokens_only else phases:
                    rss = _phase(session, clock, drone.pid, "strangers", prefix, args.phase_s)
                    median = statistics.median(rss)
                    print(
                        f"{name:<34} {rss[0]:>12.1f} {median:>6.1f} {max(rss):>6.1f}"
                        f" {rss[-1]:>6.1f}"
                    )
                    over = "  ".join(
                        f"{t}s {mb:.0f}" for t, mb in enumerate(rss) if t % args.every_s == 0
                    )
                    print(f"  MB over time: {over}", flush=True)
            finally:
                for process in (drone, beacons):
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(process.pid, signal.SIGINT)
                    process.wait(20)
        log = (folder / "drone.log").read_text()
        stats = json.loads(log.split("drone: stats ")[1].splitlines()[0])
        dropped = stats["dropped"]
        print(
            f"drone: {stats['beacons']} members at the end, {stats['beacons_refused']} tokens"
            f" refused, rssi/not_member {dropped.get('rssi/not_member', 0)},"
            f" beacon/overflow {dropped.get('beacon/overflow', 0)},"
            f" rssi/overflow {dropped.get('rssi/overflow', 0)},"
            f" rssi/superseded {dropped.get('rssi/superseded', 0)},"
            f" rssi/oversize {dropped.get('rssi/oversize', 0)};"
            f" output cache depths {stats['cache_depth']}, declared anew"
            f" {stats['cache_resized']} times"
        )


if __name__ == "__main__":
    main()
