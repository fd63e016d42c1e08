"""What serving a mission live to Foxglove costs the drone: ``python -m bench live``.

Real missions (``run_mission``, 60 static beacons at 10 Hz in 6 processes, 15 s of
mission time at time scale 1, loopback), in turn: without ``--live``; with it and one
WebSocket client (tests/foxglove_client.py, a process of its own, as the Foxglove app
is, started and loaded before the mission) subscribed to the views that the Foxglove
layout shows; and with one subscribed to every channel, the raw RSSI included. For each
run the drone's control tick lateness (its deadline loop's wake-up jitter) p50 / p99 /
max, from the drone's stats line; then the median over the rounds of each kind. About
6 minutes on 2 cores.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

BEACONS = 60
SECONDS = 15.0
ROUNDS = 5
PER_PROCESS = 10
"""Beacons per process, as ``bench zenoh`` runs its 60-beacon mission."""


def _scenario(folder: Path) -> Path:
    path = folder / "live.toml"
    path.write_text(
        f"""[mission]
name = "benchlive"
duration_s = {SECONDS}
seed = 1
dt_s = 0.1
[radio]
rate_hz = 10.0
[targets]
count = {BEACONS}
area = [0.0, 0.0, 25.0, 25.0]
""",
        encoding="utf-8",
    )
    return path


VIEWS = (
    "/viz/drone/pose",
    "/viz/tf",
    "/viz/drone/path",
    "/viz/targets/true",
    "/viz/targets/estimated",
    "/viz/circles",
    "/viz/coverage",
    "/viz/log",
)
"""What the Foxglove layout of foxglove/ shows: the views (no raw RSSI topic)."""


def one_run(work: Path, subscribe: tuple[str, ...] | None) -> tuple[dict[str, float], int]:
    """(the drone's loop lateness figures in µs, messages the client received);
    ``subscribe`` None: no --live; ``()``: a client of every channel; else of those."""
    from groundstation.launcher import run_mission
    from shared.session import free_loopback_port

    folder = Path(tempfile.mkdtemp(dir=work))
    port = None if subscribe is None else free_loopback_port()
    client = None
    if port is not None:
        client = subprocess.Popen(
            [sys.executable, "-m", "tests.foxglove_client", f"ws://127.0.0.1:{port}",
             str(SECONDS + 60), *(subscribe or ())],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert client.stdout is not None
        client.stdout.readline()  # "ready": its start-up is not counted against the mission
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        run_mission(
            _scenario(folder),
            time_scale=1.0,
            out_dir=folder,
            json_only=True,
            beacons_per_process=PER_PROCESS,
            live_port=port,
        )
    received = 0
    if client is not None:
        out, _ = client.communicate(timeout=120)
        received = int(out.split()[-1]) if out.split() else 0
    log = next(folder.glob("*.logs")) / "drone.log"
    stats = json.loads(re.findall(r"drone: stats (\{.*\})", log.read_text())[-1])
    loop = stats["loop"]
    figures = {k: float(loop[k]) for k in ("late_p50_us", "late_p99_us", "late_max_us")}
    return figures, received


KINDS: dict[str, tuple[str, ...] | None] = {
    "run": None,
    "run --live, a client of the views": VIEWS,
    "run --live, a client of every channel": (),
}


def main() -> None:
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in KINDS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(ROUNDS):
            for kind, subscribe in KINDS.items():
                figures, received = one_run(Path(tmp), subscribe)
                runs[kind].append(figures)
                print(
                    f"round {r + 1} {kind:<40} tick lateness p50"
                    f" {figures['late_p50_us'] / 1000:.2f} ms, p99"
                    f" {figures['late_p99_us'] / 1000:.2f} ms, max"
                    f" {figures['late_max_us'] / 1000:.2f} ms"
                    + (f"; client received {received} messages" if subscribe is not None else ""),
                    flush=True,
                )
    print(f"\n{BEACONS} beacons x 10 Hz, {SECONDS:g} s, time scale 1; median of {ROUNDS} runs:")
    base = statistics.median(f["late_p99_us"] for f in runs["run"]) / 1000
    for kind in KINDS:
        p50 = statistics.median(f["late_p50_us"] for f in runs[kind]) / 1000
        p99 = statistics.median(f["late_p99_us"] for f in runs[kind]) / 1000
        print(f"  {kind:<40} p50 {p50:.2f} ms  p99 {p99:.2f} ms  (p99 {p99 - base:+.2f} ms)")
    print("  target: p99 within 1 ms of run")


if __name__ == "__main__":
    main()
