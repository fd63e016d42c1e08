"""What serving a mission live to Foxglove costs the drone: ``python -m bench live``.

Real missions (``run_mission``, 60 static beacons at 10 Hz, 15 s of mission time at time
scale 1, loopback), alternately without and with ``--live`` (the recorder serving every
topic and view on a Foxglove WebSocket server, one client subscribed to every channel
for the whole mission: the WebSocket client of tests/foxglove_client.py). For each run
the drone's control tick lateness (its deadline loop's wake-up jitter) p50 / p99 / max,
from the drone's stats line; then the median of the runs of each kind. About 3 minutes
on 2 cores.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import statistics
import tempfile
import threading
from pathlib import Path

BEACONS = 60
SECONDS = 15.0
ROUNDS = 3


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


def one_run(work: Path, live: bool) -> tuple[dict[str, float], int]:
    """(the drone's loop lateness figures in µs, messages the client received)."""
    from groundstation.launcher import run_mission
    from shared.session import free_loopback_port
    from tests.foxglove_client import ALL, collect, connect_when_up

    folder = Path(tempfile.mkdtemp(dir=work))
    port = free_loopback_port() if live else None
    received: list[int] = []

    def client() -> None:
        url = f"ws://127.0.0.1:{port}"
        connect_when_up(url, timeout_s=60)
        got = collect(url, {ALL}, {"never": 1}, timeout_s=SECONDS + 60)
        received.append(len(got.messages))

    watcher = threading.Thread(target=client, daemon=True) if live else None
    if watcher is not None:
        watcher.start()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        run_mission(
            _scenario(folder),
            time_scale=1.0,
            out_dir=folder,
            json_only=True,
            live_port=port,
        )
    if watcher is not None:
        watcher.join(30)
    log = next(folder.glob("*.logs")) / "drone.log"
    stats = json.loads(re.findall(r"drone: stats (\{.*\})", log.read_text())[-1])
    loop = stats["loop"]
    figures = {k: float(loop[k]) for k in ("late_p50_us", "late_p99_us", "late_max_us")}
    return figures, received[0] if received else 0


def main() -> None:
    runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(ROUNDS):
            for live in (False, True):
                figures, received = one_run(Path(tmp), live)
                runs[live].append(figures)
                print(
                    f"run {r + 1} {'live   ' if live else 'no live'}: tick lateness p50"
                    f" {figures['late_p50_us'] / 1000:.2f} ms, p99"
                    f" {figures['late_p99_us'] / 1000:.2f} ms, max"
                    f" {figures['late_max_us'] / 1000:.2f} ms"
                    + (f"; the client received {received} messages" if live else ""),
                    flush=True,
                )
    print(f"\n{BEACONS} beacons x 10 Hz, {SECONDS:g} s, time scale 1; median of {ROUNDS} runs:")
    medians = {}
    for live in (False, True):
        med = {k: statistics.median(f[k] for f in runs[live]) / 1000 for k in runs[live][0]}
        medians[live] = med
        print(
            f"  {'run --live (1 client, all channels)' if live else 'run':<38}"
            f" p50 {med['late_p50_us']:.2f} ms  p99 {med['late_p99_us']:.2f} ms"
        )
    delta = medians[True]["late_p99_us"] - medians[False]["late_p99_us"]
    print(f"  p99 difference: {delta:+.2f} ms (target: within 1 ms)")


if __name__ == "__main__":
    main()
