"""MCAP recording and reading, each beside the raw library figure of the same run.

``python -m bench mcap`` prints:

1. **Recorder rate, zero loss** — small RSSI samples (≈80 B) published flat out
   (``CongestionControl.BLOCK``) by a separate process, recorded by the real
   :class:`groundstation.recording.recorder.Recorder` into a :class:`McapSink`
   (durable: 0.5 s flush); the rate counts only runs where every seq arrived.
   Beside it: the sink alone (decode + write, no Zenoh) and ``mcap.Writer.add_message``
   alone on pre-encoded payloads. Targets: ≥ 50 000 msg/s and ≥ 0.5× the writer.
2. **Analysis read rate** — ``load_mission`` (summary check, stream read, typed decode
   into arrays) on a file of RSSI samples, against a plain ``StreamReader`` pass with
   ``json.loads`` of every payload. Target ≥ 0.8×.
3. **Memory while recording an hour of 1000 beacons at 10 Hz, fast mode** — the
   recorder's decode path and the Foxglove + MCAP sinks driven with synthetic messages
   as fast as they go (RSSI of 1000 beacons, a 1000-beacon DroneEstimate and a
   DroneState every 1000 samples, each beacon's truth once a second), RSS sampled as
   it runs over a representative stretch; the slope extrapolates to the hour's 36 M
   samples. Target: peak RSS ≤ 200 MB, flat over time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from groundstation.analysis.load import load_mission
from groundstation.recording.foxglove import FoxgloveSink, FoxgloveViews
from groundstation.recording.writer import McapSink
from shared import keys
from shared.clock import MissionClock
from shared.messages import (
    BeaconEstimate,
    DroneEstimate,
    DroneState,
    RssiSample,
    Truth,
    decode,
    encode,
)
from shared.session import ZenohOptions, free_loopback_port, loopback_endpoint, open_session

MISSION = "bench"
ROOT = Path(__file__).resolve().parent.parent
ZENOH_MESSAGES = 300_000
SINK_MESSAGES = 300_000
READ_MESSAGES = 1_000_000
MEMORY_MESSAGES = 4_000_000
BEACONS = 1000
HOUR_SAMPLES = BEACONS * 10 * 3600


def _payloads(n: int, beacons: int = 100) -> list[tuple[str, bytes]]:
    return [
        (
            keys.beacon_rssi(MISSION, f"b{i % beacons:04d}"),
            encode(
                RssiSample(
                    beacon=f"b{i % beacons:04d}", seq=i // beacons, stamp_ns=i, rssi_dbm=-61.5
                )
            ),
        )
        for i in range(n)
    ]


def writer_alone(payloads: list[tuple[str, bytes]], path: Path) -> float:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("RssiSample", "jsonschema", b"{}")
        channels: dict[str, int] = {}
        start = time.perf_counter()
        for i, (topic, data) in enumerate(payloads):
            cid = channels.get(topic)
            if cid is None:
                cid = channels[topic] = writer.register_channel(topic, "json", schema)
            writer.add_message(cid, i, data, i, 0)
        writer.finish()
        elapsed = time.perf_counter() - start
    return len(payloads) / elapsed


def sink_alone(payloads: list[tuple[str, bytes]], path: Path) -> float:
    """What the recorder's thread does per sample, without Zenoh: decode, then write."""
    with McapSink(path) as sink:
        start = time.perf_counter()
        for i, (topic, data) in enumerate(payloads):
            message = decode(RssiSample, data)
            sink.write(topic, RssiSample, data, i, message.stamp_ns)
    return len(payloads) / (time.perf_counter() - start)


PUBLISHER = """
import sys, time, zenoh
from shared import keys
from shared.messages import RssiSample, encode
from shared.session import ZenohOptions, open_session
endpoint, n = sys.argv[1], int(sys.argv[2])
beacons = 100
payloads = [encode(RssiSample(beacon=f"b{i % beacons:04d}", seq=i // beacons, stamp_ns=i,
            rssi_dbm=-61.5)) for i in range(n)]
with open_session(ZenohOptions(connect=(endpoint,))) as session:
    token = session.liveliness().declare_subscriber(keys.all_alive("bench"), history=True)
    deadline = time.monotonic() + 20
    while token.try_recv() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    pubs = [session.declare_publisher(keys.beacon_rssi("bench", f"b{b:04d}"),
            congestion_control=zenoh.CongestionControl.BLOCK) for b in range(beacons)]
    time.sleep(0.3)
    start = time.perf_counter()
    for i, payload in enumerate(payloads):
        pubs[i % beacons].put(payload)
    print(n / (time.perf_counter() - start), flush=True)
    time.sleep(0.5)
"""


def _child_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT))


def _publisher(endpoint: str, n: int) -> subprocess.Popen[str]:
    """The :data:`PUBLISHER` process: ``n`` samples to ``endpoint``; prints its put rate."""
    return subprocess.Popen(
        [sys.executable, "-c", PUBLISHER, endpoint, str(n)],
        cwd=ROOT,
        env=_child_env(),
        stdout=subprocess.PIPE,
        text=True,
    )


def subscriber_alone(n: int) -> tuple[float, int]:
    """(rate, received) of a bare FIFO subscriber (recv + to_bytes): Zenoh's own ceiling."""
    import zenoh

    endpoint = loopback_endpoint(free_loopback_port())
    with open_session(ZenohOptions(listen=(endpoint,))) as session:
        sub = session.declare_subscriber(
            keys.mission_all(MISSION), zenoh.handlers.FifoChannel(1 << 16)
        )
        token = session.liveliness().declare_token(keys.alive(MISSION, "recorder", "bare"))
        child = _publisher(endpoint, n)
        received = 0
        first = last = time.monotonic()
        while received < n:
            sample = sub.handler.try_recv()
            if sample is None:
                if time.monotonic() - last > 5.0:
                    break
                time.sleep(0.0005)
                continue
            sample.payload.to_bytes()
            last = time.monotonic()
            if received == 0:
                first = last
            received += 1
        child.communicate(timeout=60)
        token.undeclare()
        sub.undeclare()
    return (received / (last - first) if last > first else float("nan"), received)


def recorder_over_zenoh(n: int, path: Path) -> tuple[float, int, float]:
    """(recorder rate msg/s, messages recorded, publisher rate) for ``n`` samples."""
    from groundstation.recording.recorder import Recorder

    endpoint = loopback_endpoint(free_loopback_port())
    with open_session(ZenohOptions(listen=(endpoint,))) as session, McapSink(path) as sink:
        recorder = Recorder(session, MISSION, sink, MissionClock(time.time_ns()))
        with recorder:
            child = _publisher(endpoint, n)
            first: float | None = None
            last_count, last_change = 0, time.monotonic()
            while True:
                count = sink.messages
                now = time.monotonic()
                if count and first is None:
                    first = now
                if count != last_count:
                    last_count, last_change = count, now
                if count >= n + 1 or now - last_change > 5.0:  # + the recorder's own token
                    break
                time.sleep(0.002)
            done = last_change
            out, _ = child.communicate(timeout=60)
    rssi = _distinct_samples(path)
    publisher_rate = float(out.strip().splitlines()[-1]) if out.strip() else float("nan")
    elapsed = done - (first or done)
    return (rssi / elapsed if elapsed > 0 else float("nan"), rssi, publisher_rate)


def _distinct_samples(path: Path) -> int:
    """Distinct (beacon, seq) RSSI samples in the file: == published means no loss."""
    seen: set[tuple[str, int]] = set()
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic.endswith("/rssi"):
                sample = decode(RssiSample, message.data)
                seen.add((sample.beacon, sample.seq))
    return len(seen)


def plain_read(path: Path) -> float:
    start = time.perf_counter()
    n = 0
    with open(path, "rb") as f:
        for record in StreamReader(f).records:
            if isinstance(record, Message):
                json.loads(record.data)
                n += 1
    return n / (time.perf_counter() - start)


def analysis_read(path: Path) -> float:
    start = time.perf_counter()
    data = load_mission(path)
    elapsed = time.perf_counter() - start
    return data.messages / elapsed


def rss_mb(field: str = "VmRSS") -> float:
    """This process's resident set (``VmRSS``) or its peak (``VmHWM``), MB (Linux)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _drone_messages(
    ids: list[str], positions: np.ndarray, tick: int, t: int
) -> tuple[DroneState, DroneEstimate]:
    """The drone's state and estimate of one tick, hovering over every beacon."""
    state = DroneState(
        drone="d1",
        seq=tick,
        stamp_ns=t,
        position=(50.0, 50.0, 20.0),
        heading_rad=0.0,
        speed_mps=0.0,
        mode="HOVERING",
        beacons=len(ids),
    )
    estimate = DroneEstimate(
        drone="d1",
        seq=tick,
        stamp_ns=t,
        beacons=tuple(
            BeaconEstimate(
                beacon=b,
                range_m=10.0,
                range_rate_mps=0.0,
                position=(float(positions[k, 0]), float(positions[k, 1])),
            )
            for k, b in enumerate(ids)
        ),
        center=(50.0, 50.0),
        radius_m=70.0,
    )
    return state, estimate


def memory_run(path: Path, n: int) -> tuple[list[tuple[int, float]], float, float]:
    """RSS samples (messages, MB), peak RSS (MB) and rate while recording ``n`` samples."""
    ids = [f"b{i:04d}" for i in range(BEACONS)]
    rssi_topics = [keys.beacon_rssi(MISSION, b) for b in ids]
    truth_topics = [keys.truth_beacon(MISSION, b) for b in ids]
    positions = np.random.default_rng(1).uniform(0, 100, (BEACONS, 2))
    samples: list[tuple[int, float]] = []
    inner = McapSink(path)
    sink = FoxgloveSink(inner, FoxgloveViews(MISSION))
    lock = threading.Lock()  # as in the recorder
    start = time.perf_counter()
    with sink:
        for i in range(n):
            b = i % BEACONS
            tick = i // BEACONS
            t = tick * 100_000_000 + b
            payload = encode(
                RssiSample(beacon=ids[b], seq=tick, stamp_ns=t, rssi_dbm=-70.0 + b % 7)
            )
            message = decode(RssiSample, payload)
            with lock:
                sink.write(rssi_topics[b], RssiSample, payload, t, message.stamp_ns)
            if b == BEACONS - 1:  # once per tick: the drone's state and estimate
                state, estimate = _drone_messages(ids, positions, tick, t)
                with lock:
                    sink.write(keys.drone_state(MISSION, "d1"), DroneState, encode(state), t, t)
                    sink.write(
                        keys.drone_estimate(MISSION, "d1"), DroneEstimate, encode(estimate), t, t
                    )
            if tick % 10 == 0:  # each beacon's truth once a second
                truth = Truth(
                    id=ids[b], stamp_ns=t, position=(float(positions[b, 0]), float(positions[b, 1]))
                )
                with lock:
                    sink.write(truth_topics[b], Truth, encode(truth), t, t)
            if i % 250_000 == 0:
                samples.append((i, rss_mb()))
    rate = n / (time.perf_counter() - start)
    samples.append((n, rss_mb()))
    peak = rss_mb("VmHWM")  # not ru_maxrss: after fork + exec it can report the parent's
    return samples, peak, rate


def memory_main() -> None:
    """Run :func:`memory_run` in this (fresh) process; print one JSON line."""
    with tempfile.TemporaryDirectory(prefix="mcap-bench-mem-") as tmp:
        samples, peak, rate = memory_run(Path(tmp) / "mem.mcap", MEMORY_MESSAGES)
    print(json.dumps({"samples": samples, "peak": peak, "rate": rate}))


def _memory_in_child() -> dict[str, Any]:
    result = subprocess.run(
        [sys.executable, "-c", "from bench.mcap_bench import memory_main; memory_main()"],
        cwd=ROOT,
        env=_child_env(),
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    doc: dict[str, Any] = json.loads(result.stdout.strip().splitlines()[-1])
    return doc


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="mcap-bench-") as tmp:
        d = Path(tmp)
        payloads = _payloads(SINK_MESSAGES)
        w = writer_alone(payloads, d / "w.mcap")
        s = sink_alone(payloads, d / "s.mcap")
        bare, bare_n = subscriber_alone(ZENOH_MESSAGES)
        z, recorded, pub = recorder_over_zenoh(ZENOH_MESSAGES, d / "z.mcap")
        lost = ZENOH_MESSAGES - recorded
        print("1. recording small RSSI samples (~80 B), msg/s")
        print(f"   mcap Writer.add_message alone        {w:>10,.0f}")
        print(f"   McapSink alone (decode + write)      {s:>10,.0f}   {s / w:.2f}x the writer")
        print(f"   zenoh-python FIFO subscriber alone   {bare:>10,.0f}   ({bare_n:,} received)")
        print(
            f"   Recorder over Zenoh, 2 processes     {z:>10,.0f}   {z / w:.2f}x the writer,"
            f" {z / bare:.2f}x the bare subscriber"
        )
        print(
            f"     {recorded:,}/{ZENOH_MESSAGES:,} distinct samples recorded (lost {lost});"
            f" publisher put rate {pub:,.0f} msg/s"
        )
        print(
            f"   target >= 50,000: {_met(z >= 50_000 and lost == 0)}; >= 0.5x: {_met(z >= 0.5 * w)}"
        )

        read_file = d / "read.mcap"
        with McapSink(read_file) as sink:
            for i, (topic, data) in enumerate(_payloads(READ_MESSAGES)):
                sink.write(topic, RssiSample, data, i, i)
        plain = plain_read(read_file)
        ours = analysis_read(read_file)
        print(f"2. reading {READ_MESSAGES:,} RSSI samples, msg/s")
        print(f"   StreamReader + json.loads            {plain:>10,.0f}")
        print(
            f"   analyze's load_mission               {ours:>10,.0f}   {ours / plain:.2f}x"
            f" (target >= 0.8x: {_met(ours >= 0.8 * plain)})"
        )

    mem = _memory_in_child()
    samples = [(int(m), float(r)) for m, r in mem["samples"]]
    xs = np.array([m for m, _ in samples], dtype=float)
    ys = np.array([r for _, r in samples])
    half = len(xs) // 2
    slope = float(np.polyfit(xs[half:], ys[half:], 1)[0]) * 1e6  # MB per million samples
    hour = slope * HOUR_SAMPLES / 1e6
    seconds = MEMORY_MESSAGES / (BEACONS * 10)
    print(
        f"3. memory, 1000 beacons at 10 Hz, fast mode: {MEMORY_MESSAGES:,} RSSI samples"
        f" ({seconds:.0f} s of mission) at {mem['rate']:,.0f} msg/s, fresh process"
    )
    shown = samples[:: max(1, len(samples) // 8)]
    print("   RSS MB at " + ", ".join(f"{m / 1e6:.2f}M {r:.0f}" for m, r in shown))
    print(
        f"   peak RSS {mem['peak']:.0f} MB; slope over the second half {slope:+.2f} MB"
        f" per million samples -> {hour:+.1f} MB over the hour's {HOUR_SAMPLES / 1e6:.0f} M"
    )
    print(f"   target peak <= 200 MB and flat: {_met(mem['peak'] <= 200 and abs(hour) < 20)}")


if __name__ == "__main__":
    main()
