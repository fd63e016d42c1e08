"""The distributed mission's figures, each beside raw zenoh-python in the same run.

``python -m bench zenoh`` prints:

1. publish → drone receipt delay (p50, p99) with 60 beacons at 10 Hz (600 samples/s):
   the beacon sets each sample's Zenoh timestamp when it puts it, the drone's intake
   thread compares it with the wall clock on receipt; raw: a bare publisher process
   (60 keys, 10 Hz, its send time in the payload) and a bare subscriber process (FIFO
   channel, ``recv()`` in a thread) on the same loopback hub. Also shown: the *age* of
   a sample on receipt, from the time its reading is for (the tick it was taken on),
   which adds the beacon's own wake-up and its turn among the beacons of its process.
2. the control loop's tick jitter (p50, p99 of wake-up lateness) in that mission; raw:
   a bare deadline loop (``Event.wait`` to ``next += period``, no work) running beside
   it, under the same load.
3. the largest group the drone and the recorder keep up with at 10 Hz: missions of
   100, 250, 500, 1000, 2000 beacons (``--beacons-per-process`` hosting many per
   process), each checked for samples lost (seq gaps at the drone and in the MCAP file,
   samples published vs recorded) and the loop on time (no skipped tick, p99 lateness
   below a tenth of the period); raw: a bare publisher/subscriber pair at the same
   message rate, counting what is lost. Stops at the first size that fails.

Every run is a real ``python -m groundstation run`` mission (``run_mission``) at time
scale 1 on loopback; the whole bench takes about 3-5 minutes on 2 cores.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from bench.groups import group_scenario
from shared.clock import percentile_us

SIZES = (100, 250, 500, 1000, 2000)
DELAY_BEACONS = 60
RATE_HZ = 10.0
DELAY_SECONDS = 12.0
STEP_SECONDS = 8.0


# -- raw zenoh-python, as subprocesses: ``python -m bench.zenoh_bench raw-…`` ------------------
def _raw_config(connect: str) -> zenoh.Config:
    config = zenoh.Config()
    for key, value in (
        ("mode", "peer"),
        ("scouting/multicast/enabled", False),
        ("listen/endpoints", ["tcp/127.0.0.1:0"]),
        ("connect/endpoints", [connect]),
    ):
        config.insert_json5(key, json.dumps(value))
    return config


def _raw_pub(connect: str, keys: int, rate_hz: float, seconds: float) -> None:
    """Publish ``keys`` keys at ``rate_hz`` each: payload = seq + monotonic ns."""
    with zenoh.open(_raw_config(connect)) as session:
        pubs = [
            session.declare_publisher(
                f"raw/k{i}", congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            for i in range(keys)
        ]
        time.sleep(1.0)  # let the subscriber's interest arrive
        period = 1.0 / rate_hz
        stop = threading.Event()
        start = time.monotonic()
        tick = 0
        while time.monotonic() - start < seconds:
            deadline = start + tick * period
            delay = deadline - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            for pub in pubs:
                pub.put(f"{tick} {time.monotonic_ns()}".encode())
            tick += 1
        for pub in pubs:
            pub.undeclare()
    print(json.dumps({"sent": tick * keys}))


def _raw_sub(connect: str, seconds: float) -> None:
    """Receive ``raw/**`` for ``seconds``: delays and seq gaps."""
    delays: list[int] = []
    last: dict[str, int] = {}
    lost = 0
    received = 0
    with zenoh.open(_raw_config(connect)) as session:
        sub = session.declare_subscriber("raw/**", zenoh.handlers.FifoChannel(1 << 16))
        handler = sub.handler
        done = threading.Event()

        def take() -> None:
            nonlocal lost, received
            while True:
                try:
                    sample = handler.recv()
                except zenoh.ZError:
                    return
                now = time.monotonic_ns()
                seq_text, stamp = sample.payload.to_bytes().split()
                delays.append(now - int(stamp))
                key = str(sample.key_expr)
                seq = int(seq_text)
                previous = last.get(key)
                if previous is not None and seq > previous + 1:
                    lost += seq - previous - 1
                last[key] = seq
                received += 1

        thread = threading.Thread(target=take)
        thread.start()
        print("ready", flush=True)
        done.wait(seconds)
        sub.undeclare()
        thread.join()
    print(json.dumps({"received": received, "lost": lost, **_percentiles(delays)}))


def _raw_loop(seconds: float, period_s: float) -> None:
    """A bare deadline loop with no work: its wake-up lateness."""
    stop = threading.Event()
    late: list[int] = []
    period_ns = round(period_s * 1e9)
    start = time.monotonic_ns()
    tick = 0
    while time.monotonic_ns() - start < seconds * 1e9:
        deadline = start + tick * period_ns
        now = time.monotonic_ns()
        while now < deadline:
            stop.wait((deadline - now) / 1e9)
            now = time.monotonic_ns()
        late.append(now - deadline)
        tick += 1
    print(json.dumps(_percentiles(late)))


def _percentiles(values_ns: list[int]) -> dict[str, float | None]:
    """p50 and p99 in µs, counted as the drone counts its own (shared.clock)."""
    return {"p50_us": percentile_us(values_ns, 50), "p99_us": percentile_us(values_ns, 99)}


# -- helpers ----------------------------------------------------------------------------------
def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "bench.zenoh_bench", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )


def _result(process: subprocess.Popen[str], timeout_s: float) -> dict[str, object]:
    try:
        out, _ = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        out, _ = process.communicate()
    lines = [line for line in out.splitlines() if line.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def raw_pub_sub(keys: int, rate_hz: float, seconds: float) -> dict[str, object]:
    """A bare publisher and subscriber on a hub session of this process."""
    from shared.session import ZenohOptions, free_loopback_port, loopback_endpoint, open_session

    endpoint = loopback_endpoint(free_loopback_port())
    with open_session(ZenohOptions(listen=(endpoint,))):
        sub = _spawn("raw-sub", endpoint, str(seconds + 2.0))
        assert sub.stdout is not None
        sub.stdout.readline()  # "ready"
        pub = _spawn("raw-pub", endpoint, str(keys), str(rate_hz), str(seconds))
        sent = _result(pub, seconds + 30)
        received = _result(sub, seconds + 30)
    return {**received, **sent}


@dataclass
class Mission:
    beacons: int
    seconds: float
    drone: dict[str, object]
    published: int
    recorded: int
    recorder_gaps: int
    recorder_dropped: str
    exit_code: int

    @property
    def lost_at_drone(self) -> int:
        dropped = self.drone.get("dropped") or {}
        assert isinstance(dropped, dict)
        return sum(
            int(dropped.get(reason, 0))
            for reason in ("rssi/lost", "rssi/overflow", "rssi/superseded")
        )

    @property
    def loop(self) -> dict[str, object]:
        loop = self.drone.get("loop") or {}
        assert isinstance(loop, dict)
        return loop

    def on_time(self, period_ms: float) -> bool:
        p99 = self.loop.get("late_p99_us")
        return (
            self.loop.get("skipped") == 0
            and isinstance(p99, int | float)
            and p99 / 1000 < period_ms / 10
        )

    def kept_up(self, period_ms: float) -> bool:
        return (
            self.lost_at_drone == 0
            and self.recorder_gaps == 0
            and self.recorded == self.published
            and self.on_time(period_ms)
        )


def run_group(beacons: int, per_process: int, seconds: float, work: Path) -> Mission:
    """A real mission of ``beacons`` static targets for ``seconds`` at time scale 1."""
    from groundstation.launcher import run_mission
    from groundstation.recording.readback import read_mission

    folder = work / f"g{beacons}"
    folder.mkdir()
    scenario = group_scenario(folder / "bench.toml", f"bench{beacons}", beacons, seconds, RATE_HZ)
    with contextlib.redirect_stdout(io.StringIO()):
        code = run_mission(
            scenario,
            time_scale=1.0,
            out_dir=folder,
            json_only=True,
            beacons_per_process=per_process,
        )
    mcap = next(folder.glob("*.mcap"))
    drone, published, dropped = _from_logs(mcap.with_suffix(".logs"))
    _, info = read_mission(
        mcap,
        f"bench{beacons}",
        "d1",
        duration_s=seconds,
        period_s=0.1,  # bench.groups' dt_s
        camera_fov_rad=1.57,
        strategy="paper",
    )
    recorded = sum(n for topic, n in info.topics.items() if topic.endswith("/rssi"))
    return Mission(
        beacons=beacons,
        seconds=seconds,
        drone=drone,
        published=published,
        recorded=recorded,
        recorder_gaps=sum(info.seq_gaps.values()),
        recorder_dropped=dropped,
        exit_code=code,
    )


def _from_logs(logs: Path) -> tuple[dict[str, object], int, str]:
    """From a mission's process logs: the drone's last stats, the samples the beacons
    published and the recorder's last count of drops."""
    found = re.findall(r"drone: stats (\{.*\})", (logs / "drone.log").read_text())
    published = sum(
        int(m)
        for log in logs.glob("beacon*.log")
        for m in re.findall(r'"published": (\d+)', log.read_text())
    )
    dropped = re.findall(r'"dropped":(\{[^}]*\})', (logs / "recorder.log").read_text())
    return json.loads(found[-1]) if found else {}, published, dropped[-1] if dropped else "?"


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min) {five:.2f} (5 min)"


def _ms(value: object) -> str:
    return f"{value / 1000:.2f}" if isinstance(value, int | float) else "-"


def main() -> None:
    period_ms = 1000 / RATE_HZ
    print("command: python -m bench zenoh   (time scale 1, loopback, this machine)")
    print(f"cpus: {os.cpu_count()}, python {sys.version.split()[0]}, {_load()}")
    with tempfile.TemporaryDirectory(prefix="rangecover-bench-") as tmp:
        work = Path(tmp)
        _delay_table(work, period_ms)
        largest = _size_table(work, period_ms)
        print()
        print(f"largest group kept up at {RATE_HZ:g} Hz: {largest} beacons (target ≥ 1000)")
        print(f"at the end: {_load()}")


def _delay_table(work: Path, period_ms: float) -> None:
    """Delay, jitter, work, age and loss: 60 beacons at 10 Hz, ours beside raw Zenoh."""
    raw = raw_pub_sub(DELAY_BEACONS, RATE_HZ, DELAY_SECONDS)
    loop = _spawn("raw-loop", str(DELAY_SECONDS + 6), str(period_ms / 1000))
    ours = run_group(DELAY_BEACONS, 10, DELAY_SECONDS, work)
    raw_loop = _result(loop, 60)
    print()
    print(f"{'figure':<52} {'rangecover':>16} {'raw zenoh-python':>18}   target")
    print(
        f"{'delay publish→drone p50 / p99 (ms), 60 beacons × 10 Hz':<52}"
        f" {_ms(ours.drone.get('delay_p50_us')):>7} / {_ms(ours.drone.get('delay_p99_us')):<6}"
        f" {_ms(raw.get('p50_us')):>9} / {_ms(raw.get('p99_us')):<6}   p99 ≤ 1 ms"
    )
    print(
        f"{'control tick jitter p50 / p99 (ms), 10 Hz':<52}"
        f" {_ms(ours.loop.get('late_p50_us')):>7} / {_ms(ours.loop.get('late_p99_us')):<6}"
        f" {_ms(raw_loop.get('p50_us')):>9} / {_ms(raw_loop.get('p99_us')):<6}   p99 ≤ 2 ms"
    )
    print(
        f"{'control tick work p99 (ms), 60 beacons':<52}"
        f" {_ms(ours.loop.get('work_p99_us')):>16} {'-':>18}"
    )
    print(
        f"{'age of a sample on receipt p50 / p99 (ms)':<52}"
        f" {_ms(ours.drone.get('age_p50_us')):>7} / {_ms(ours.drone.get('age_p99_us')):<6}"
        f" {'-':>18}"
    )
    print(
        f"{'samples lost (drone seq gaps / raw seq gaps)':<52}"
        f" {ours.lost_at_drone:>16} {raw.get('lost', '-')!s:>18}"
    )


def _size_table(work: Path, period_ms: float) -> int:
    """Ever larger groups until one is not kept up with; the largest that was."""
    print()
    print(
        f"{'beacons':>7} {'procs':>5} {'published':>9} {'recorded':>9} {'lost@drone':>10}"
        f" {'gaps@mcap':>9} {'skipped':>7} {'late p99 ms':>11} {'work p99 ms':>11}"
        f" {'kept up':>7}"
        f" | {'raw sent':>9} {'raw lost':>8} {'raw p99 ms':>10}"
    )
    largest = 0
    for size in SIZES:
        per_process = 100 if size <= 500 else 200
        mission = run_group(size, per_process, STEP_SECONDS, work)
        raw_step = raw_pub_sub(size, RATE_HZ, STEP_SECONDS)
        ok = mission.kept_up(period_ms)
        procs = -(-size // per_process)
        print(
            f"{size:>7} {procs:>5} {mission.published:>9} {mission.recorded:>9}"
            f" {mission.lost_at_drone:>10} {mission.recorder_gaps:>9}"
            f" {mission.loop.get('skipped', '-')!s:>7}"
            f" {_ms(mission.loop.get('late_p99_us')):>11}"
            f" {_ms(mission.loop.get('work_p99_us')):>11} {'yes' if ok else 'NO':>7}"
            f" | {raw_step.get('sent', '-')!s:>9} {raw_step.get('lost', '-')!s:>8}"
            f" {_ms(raw_step.get('p99_us')):>10}",
            flush=True,
        )
        if not ok:
            break
        largest = size
    return largest


def _cli(argv: list[str]) -> None:
    command, *rest = argv
    if command == "raw-pub":
        _raw_pub(rest[0], int(rest[1]), float(rest[2]), float(rest[3]))
    elif command == "raw-sub":
        _raw_sub(rest[0], float(rest[1]))
    elif command == "raw-loop":
        _raw_loop(float(rest[0]), float(rest[1]))
    else:
        raise SystemExit(f"unknown command {command!r}")


if __name__ == "__main__":
    _cli(sys.argv[1:])
