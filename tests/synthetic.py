"""A synthetic mission recording with known geometry, written with the real sinks.

Three static targets b1 (-2, 0), b2 (2, 0), b3 (0, 1): Welzl's circle is centred at
(0, 0) with radius 2. By default the drone flies from (0, -6) north at 0.5 m/s, reaches
(0, 0) at t = 12 s (mode ASCENDING: stopped over the centre), hovers from 13 s (goal
reached: the mission's end) and the recording goes on to 20 s; altitude 5 m, camera
φ = π/2 (footprint 5 m). Known values (see tests/test_analysis.py): every target in
view from t = 4 s (share 9/13 of the mission), ratio ≤ 1.1 from t ≈ 10.2 s, final
ratio 1. RSSI at 10 Hz per beacon, delivered 2 ms after its stamp; b2 loses seq 50
and 51, b3 repeats seq 10. Estimates are the truth + 0.1 m in x from t = 5 s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from groundstation.recording.foxglove import FoxgloveSink, FoxgloveViews
from groundstation.recording.metadata import write_header
from groundstation.recording.split import SplittingSink
from groundstation.recording.topics import LivelinessChange
from groundstation.recording.writer import McapSink
from shared import keys
from shared.messages import (
    BeaconEstimate,
    Command,
    CommandReply,
    DroneEstimate,
    DroneState,
    LogRecord,
    Message,
    RssiSample,
    Truth,
    encode,
)

EXAMPLE_MESSAGES: dict[type[Message], Message] = {
    RssiSample: RssiSample(beacon="b01", seq=3, stamp_ns=1_000, rssi_dbm=-52.5),
    DroneState: DroneState(
        drone="d1",
        seq=1,
        stamp_ns=5,
        position=(1.0, 2.0, 5.0),
        heading_rad=4.7,
        speed_mps=0.5,
        mode="NAVIGATING",
        farthest="b02",
        max_range_m=6.1,
        beacons=10,
        dropped={"rssi/decode": 2},
    ),
    DroneEstimate: DroneEstimate(
        drone="d1",
        seq=2,
        stamp_ns=7,
        beacons=(BeaconEstimate(beacon="b01", range_m=3.0, range_rate_mps=-0.1),),
        center=(4.0, 5.0),
        radius_m=5.5,
    ),
    Truth: Truth(id="b01", stamp_ns=9, position=(3.0, 4.0), heading_rad=1.0),
    Command: Command(command="start"),
    CommandReply: CommandReply(ok=False, mode="IDLE", error="unknown command"),
    LogRecord: LogRecord(role="drone", id="d1", stamp_ns=3, level=2, message="hi"),
}
"""One valid message of every type of shared.messages (a value per field kind)."""

MISSION = "syn"
TARGETS = {"b1": (-2.0, 0.0), "b2": (2.0, 0.0), "b3": (0.0, 1.0)}
NS = 1_000_000_000
STEP_NS = 100_000_000
DELAY_NS = 2_000_000
DURATION_NS = 20 * NS

SCENARIO = """
[mission]
name = "syn"
duration_s = 20.0
seed = 1
dt_s = 0.1

[drone]
start = [0.0, -6.0]
heading_rad = 1.5707963267948966
altitude_m = 5.0
camera_fov_rad = 1.5707963267948966

[radio]
tx_power_dbm = -40.0
path_loss_exponent = 2.0
shadowing_sigma_db = 0.0
rate_hz = 10.0

[[beacon]]
id = "b1"
position = [-2.0, 0.0]
[[beacon]]
id = "b2"
position = [2.0, 0.0]
[[beacon]]
id = "b3"
position = [0.0, 1.0]
"""

Path3 = Callable[[int], tuple[float, float, float]]


def straight(t_ns: int) -> tuple[float, float, float]:
    """(0, -6) north at 0.5 m/s until (0, 0) at 12 s, then still; z = 5."""
    y = min(-6.0 + 0.5 * t_ns / NS, 0.0)
    return (0.0, y, 5.0)


def l_shaped(t_ns: int) -> tuple[float, float, float]:
    """East from (-4, -6) to (0, -6) in 8 s, then north to (0, 0) in 12 s."""
    t = t_ns / NS
    if t <= 8.0:
        return (-4.0 + 0.5 * t, -6.0, 5.0)
    return (0.0, min(-6.0 + 0.5 * (t - 8.0), 0.0), 5.0)


def mode_at(t_ns: int) -> str:
    if t_ns < 12 * NS:
        return "NAVIGATING"
    return "ASCENDING" if t_ns < 13 * NS else "HOVERING"


def rssi_at(drone: tuple[float, float, float], target: tuple[float, float]) -> float:
    d = math.sqrt((drone[0] - target[0]) ** 2 + (drone[1] - target[1]) ** 2 + drone[2] ** 2)
    return -40.0 - 20.0 * math.log10(d)


def write_mission(
    path: Path,
    *,
    flight: Path3 = straight,
    foxglove: bool = True,
    scenario_file: Path | None = None,
    extra: Callable[[McapSink], None] | None = None,
    chunk_size: int = 1 << 20,
    idle_s: float = 0.0,
    split_s: float | None = None,
) -> Path:
    """Write the synthetic mission to ``path`` (see the module doc; ``split_s``: as parts
    ``<stem>_000.mcap``, … of that much log time each). ``idle_s``: the drone
    is brought up that long (mission time) before it is started: IDLE at its start pose,
    the beacons publishing, no estimate yet; then the same mission, ``idle_s`` later."""
    idle_ns = round(idle_s * NS)
    options: dict[str, Any] = {"chunk_size": chunk_size, "flush_interval_s": None, "fsync": False}
    inner: McapSink | SplittingSink = (
        McapSink(path, **options)
        if split_s is None
        else SplittingSink(path, split_duration_s=split_s, **options)
    )
    sink = FoxgloveSink(inner, FoxgloveViews(MISSION, math.pi / 2)) if foxglove else inner
    if scenario_file is None:
        scenario_file = path.with_suffix(".toml")
        scenario_file.write_text(SCENARIO)
    with sink:
        write_header(sink, MISSION, scenario_file, None, epoch_ns=0, time_scale=1.0)
        for ident in TARGETS:
            change = LivelinessChange(role="beacon", id=ident, alive=True, stamp_ns=0)
            key = keys.alive(MISSION, "beacon", ident)
            sink.write(key, LivelinessChange, encode(change), 0, 0)
        log = LogRecord(role="drone", id="d1", stamp_ns=0, level=2, message="take-off")
        sink.write(keys.log(MISSION, "drone", "d1"), LogRecord, encode(log), 0, 0)
        seqs = {ident: 0 for ident in TARGETS}
        for k in range((DURATION_NS + idle_ns) // STEP_NS + 1):
            t = k * STEP_NS
            flown = t - idle_ns
            pos = flight(max(flown, 0))
            for ident, xy in TARGETS.items():
                seq = seqs[ident]
                seqs[ident] += 1
                rel = seq - idle_ns // STEP_NS  # losses and repeats: in mission time
                if ident == "b2" and rel in (50, 51):
                    continue
                sample = RssiSample(beacon=ident, seq=seq, stamp_ns=t, rssi_dbm=rssi_at(pos, xy))
                payload = encode(sample)
                topic = keys.beacon_rssi(MISSION, ident)
                sink.write(topic, RssiSample, payload, t + DELAY_NS, t)
                if ident == "b3" and rel == 10:
                    sink.write(topic, RssiSample, payload, t + DELAY_NS, t)
                truth = Truth(id=ident, stamp_ns=t, position=xy)
                sink.write(keys.truth_beacon(MISSION, ident), Truth, encode(truth), t, t)
            mode = "IDLE" if flown < 0 else mode_at(flown)
            state = DroneState(
                drone="d1",
                seq=k,
                stamp_ns=t,
                position=pos,
                heading_rad=math.pi / 2,
                speed_mps=0.5 if mode == "NAVIGATING" else 0.0,
                mode=mode,
                farthest="b3",
                max_range_m=max(math.hypot(pos[0] - x, pos[1] - y) for x, y in TARGETS.values()),
                beacons=3,
                goal_reached=mode == "HOVERING",
            )
            sink.write(keys.drone_state(MISSION, "d1"), DroneState, encode(state), t, t)
            drone_truth = Truth(id="d1", stamp_ns=t, position=pos, heading_rad=math.pi / 2)
            sink.write(keys.truth_drone(MISSION, "d1"), Truth, encode(drone_truth), t, t)
            estimate = DroneEstimate(
                drone="d1",
                seq=k,
                stamp_ns=t,
                beacons=tuple(
                    BeaconEstimate(
                        beacon=ident,
                        range_m=math.hypot(pos[0] - x, pos[1] - y),
                        range_rate_mps=0.0,
                        position=(x + 0.1, y) if flown >= 5 * NS else None,
                    )
                    for ident, (x, y) in TARGETS.items()
                ),
                center=(0.1, 0.0) if flown >= 5 * NS else None,
                radius_m=2.0 if flown >= 5 * NS else None,
            )
            sink.write(keys.drone_estimate(MISSION, "d1"), DroneEstimate, encode(estimate), t, t)
        if extra is not None:
            assert isinstance(inner, McapSink)
            extra(inner)
        sink.add_metadata("recorder", {"decode": "0"})
    return path
