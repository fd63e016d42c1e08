"""A mission's result read back from its MCAP file (the official ``mcap`` reader).

The recorded ``DroneState`` stream gives the times: the *start* (its first state in a
mode other than IDLE), the *stop* (first state in ASCENDING or HOVERING: the strategy
stopped over the centre) and the *end* (first state with ``goal_reached``, or the last
state within ``duration_s`` of the start). Times in the result count from the start,
as in ``simulate`` (which starts at 0). Positions come from the recorded truth: the
drone's true pose and every beacon's newest true position at the end;
``time_to_coverage_s`` from the same truth at every recorded state of the span
(:func:`shared.coverage.time_to_coverage`), ``confidence`` from the end's state.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from groundstation.recording.writer import RecordingError
from shared.clock import NS_PER_S
from shared.coverage import time_to_coverage
from shared.errors import MessageError
from shared.keys import chunks_after_prefix, drone_state, truth_drone
from shared.messages import DroneState, RssiSample, Truth, decode
from shared.result import MissionResult, mission_result

STOPPED_MODES = ("ASCENDING", "HOVERING")
IDLE = "IDLE"


@dataclass
class Recording:
    """What the launcher needs from a recording."""

    start_ns: int | None = None
    stop_ns: int | None = None
    goal_ns: int | None = None
    end_ns: int | None = None
    last_mode: str | None = None
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    seq_gaps: dict[str, int] = field(default_factory=dict)
    """Per beacon: samples missing between the first and last seq recorded."""


def read_mission(
    path: Path,
    mission: str,
    drone: str,
    *,
    duration_s: float,
    camera_fov_rad: float,
    strategy: str,
) -> tuple[MissionResult | None, Recording]:
    """The mission result (None if the drone never started) and the recording's facts."""
    state_topic = drone_state(mission, drone)
    drone_truth_topic = truth_drone(mission, drone)
    info = Recording()
    states: list[DroneState] = []
    drone_truth: list[Truth] = []
    beacon_truth: dict[str, list[Truth]] = {}
    last_seq: dict[str, tuple[int, int, int]] = {}
    """beacon -> (first seq, last seq, count)"""
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            for _schema, channel, message in reader.iter_messages():
                info.messages += 1
                topic = channel.topic
                info.topics[topic] = info.topics.get(topic, 0) + 1
                chunks = chunks_after_prefix(mission, topic) or []
                try:
                    if topic == state_topic:
                        states.append(decode(DroneState, message.data))
                    elif topic == drone_truth_topic:
                        drone_truth.append(decode(Truth, message.data))
                    elif len(chunks) == 3 and chunks[:2] == ["truth", "beacon"]:
                        beacon_truth.setdefault(chunks[2], []).append(decode(Truth, message.data))
                    elif len(chunks) == 3 and chunks[0] == "beacon" and chunks[2] == "rssi":
                        sample = decode(RssiSample, message.data)
                        first, last, count = last_seq.get(sample.beacon, (sample.seq, -1, 0))
                        last_seq[sample.beacon] = (first, max(last, sample.seq), count + 1)
                except MessageError:
                    continue  # the recorder writes only valid payloads; a foreign file may not
    except (OSError, McapError) as exc:
        raise RecordingError(path, f"cannot be read back: {exc}") from None
    info.seq_gaps = {b: (last - first + 1) - n for b, (first, last, n) in last_seq.items()}
    states.sort(key=lambda s: s.stamp_ns)
    spanned: list[DroneState] = []
    for state in states:
        if info.start_ns is None and state.mode != IDLE:
            info.start_ns = state.stamp_ns
        if info.start_ns is None:
            continue
        if info.stop_ns is None and state.mode in STOPPED_MODES:
            info.stop_ns = state.stamp_ns
        if state.stamp_ns - info.start_ns > round(duration_s * NS_PER_S):
            break
        info.end_ns = state.stamp_ns
        info.last_mode = state.mode
        spanned.append(state)
        if state.goal_reached:
            info.goal_ns = state.stamp_ns
            break
    if info.start_ns is None or info.end_ns is None:
        return None, info
    end = info.end_ns
    pose = _newest(drone_truth, end)
    targets = [_newest(series, end) for series in beacon_truth.values()]
    if pose is None or len(pose.position) != 3 or any(t is None for t in targets):
        return None, info
    converged = info.goal_ns is not None
    start = info.start_ns
    x, y, z = pose.position
    result = mission_result(
        converged=converged,
        time_to_converge_s=(
            (info.stop_ns - start) / NS_PER_S if converged and info.stop_ns is not None else None
        ),
        final_time_s=(end - start) / NS_PER_S,
        final_position=(x, y, z),
        final_targets=[(t.position[0], t.position[1]) for t in targets if t is not None],
        camera_fov_rad=camera_fov_rad,
        strategy=strategy,
        time_to_coverage_s=_coverage_time(
            [s.stamp_ns for s in spanned], start, drone_truth, beacon_truth, camera_fov_rad
        ),
        confidence=spanned[-1].confidence,
    )
    return result, info


def _coverage_time(
    stamps: list[int], start: int, drone: list[Truth], beacons: dict[str, list[Truth]], fov: float
) -> float | None:
    """:func:`time_to_coverage` over ``stamps`` (ns) from the newest truth at each, in
    seconds from ``start``."""
    series = [sorted(s, key=lambda t: t.stamp_ns) for s in (drone, *beacons.values())]
    keys = [[t.stamp_ns for t in s] for s in series]

    def at(j: int, stamp: int, dims: int) -> list[float]:
        i = bisect.bisect_right(keys[j], stamp) - 1
        position = series[j][i].position if i >= 0 else ()
        return list(position[:dims]) if len(position) >= dims else [np.nan] * dims

    xyz = np.array([at(0, t, 3) for t in stamps]).reshape(-1, 3)
    targets = np.array([[at(j, t, 2) for j in range(1, len(series))] for t in stamps])
    times = (np.array(stamps) - start) / NS_PER_S
    return time_to_coverage(times, xyz, targets.reshape(len(stamps), -1, 2), fov)


def _newest(series: list[Truth], until_ns: int) -> Truth | None:
    """The newest truth stamped at or before ``until_ns`` (else the oldest one)."""
    best: Truth | None = None
    for truth in series:
        if truth.stamp_ns <= until_ns and (best is None or truth.stamp_ns >= best.stamp_ns):
            best = truth
    if best is None and series:
        best = min(series, key=lambda t: t.stamp_ns)
    return best
