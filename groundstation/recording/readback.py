"""A mission's result read back from its MCAP file (the official ``mcap`` reader).

The recorded ``DroneState`` stream gives the span (:mod:`.span`: start, stop, end);
times in the result count from the start, as in ``simulate`` (which starts at 0).
The goal counts only if every state on the drone's key can be the drone's
(:func:`.span.second_writer`; ``RecordingFacts.second_writer`` says why not).
Positions come from the recorded truth: the drone's true pose and every beacon's newest
true position at the end; ``time_to_coverage_s`` from the same truth at every recorded
state of the span (:func:`shared.coverage.time_to_coverage`), ``confidence`` from the
end's state.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from groundstation.recording.span import MissionSpan, mission_span, second_writer
from groundstation.recording.writer import RecordingError
from shared.clock import NS_PER_S
from shared.coverage import motion_figures, time_to_coverage, view_figures
from shared.errors import MessageError
from shared.keys import chunks_after_prefix, drone_state, truth_drone
from shared.messages import DroneState, RssiSample, Truth, decode
from shared.result import MissionResult, mission_result

GROUND_SLACK_M = 0.5
"""A true altitude this little below zero is the ground (deeper is an error)."""


@dataclass
class RecordingFacts:
    """What the launcher tells of a recording beside the result."""

    span: MissionSpan | None = None
    last_mode: str | None = None
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    seq_gaps: dict[str, int] = field(default_factory=dict)
    """Per beacon: samples missing between the first and last seq recorded."""
    second_writer: str | None = None
    """Why the states on the drone's key cannot all be the drone's (None: they can)."""


def read_mission(
    path: Path,
    mission: str,
    drone: str,
    *,
    duration_s: float,
    period_s: float,
    camera_fov_rad: float,
    strategy: str,
    heard_second_writer: str | None = None,
) -> tuple[MissionResult | None, RecordingFacts]:
    """The mission result (None if the drone never started) and the recording's facts;
    ``period_s`` is the drone's control period, ``heard_second_writer`` what the caller
    found wrong with the states it heard live (:class:`.span.OneWriter`), if anything:
    either makes the goal not the drone's."""
    info = RecordingFacts()
    states, drone_truth, beacon_truth, last_seq = _read(
        path, mission, drone, info, round(period_s * NS_PER_S)
    )
    info.seq_gaps = {b: (last - first + 1) - n for b, (first, last, n) in last_seq.items()}
    info.second_writer = heard_second_writer or info.second_writer
    span = mission_span(
        [st.stamp_ns for st in states],
        [st.mode for st in states],
        [st.goal_reached for st in states],
        duration_s,
    )
    info.span = span
    if span is None or not span.started:
        return None, info
    info.last_mode = span.last_mode
    end = span.end_ns
    pose = _newest(drone_truth, end)
    targets = [_newest(series, end) for series in beacon_truth.values()]
    if pose is None or len(pose.position) != 3 or any(t is None for t in targets):
        return None, info
    x, y, z = pose.position
    if -GROUND_SLACK_M <= z < 0.0:
        # An autopilot's truth of a vehicle on the ground reads centimetres below its
        # home: on the ground, the camera's footprint is nil either way.
        z = 0.0
    stop = span.stop_ns
    spanned = sorted(
        (st for st in states if span.start_ns <= st.stamp_ns <= end), key=lambda st: st.stamp_ns
    )
    times, xyz, track = _truth_track(
        [st.stamp_ns for st in spanned], span.start_ns, drone_truth, beacon_truth
    )
    goal = span.goal and info.second_writer is None
    result = mission_result(
        converged=goal,
        time_to_converge_s=span.seconds_from_start(stop) if goal and stop is not None else None,
        final_time_s=span.seconds_from_start(end),
        final_position=(x, y, z),
        final_targets=[(t.position[0], t.position[1]) for t in targets if t is not None],
        camera_fov_rad=camera_fov_rad,
        strategy=strategy,
        time_to_coverage_s=time_to_coverage(times, xyz, track, camera_fov_rad),
        confidence=spanned[-1].confidence if spanned else None,
        view=view_figures(xyz, track, camera_fov_rad),
        motion=motion_figures(times, track, [st.mode for st in spanned]),
    )
    return result, info


def _read(
    path: Path, mission: str, drone: str, info: RecordingFacts, period_ns: int
) -> tuple[list[DroneState], list[Truth], dict[str, list[Truth]], dict[str, tuple[int, int, int]]]:
    """The drone's states and true poses, each beacon's truth, and per beacon (first seq,
    last seq, count) of its RSSI; message and topic counts and whether the states can all
    be the drone's (``period_ns`` its control period) go into ``info``."""
    state_topic = drone_state(mission, drone)
    drone_truth_topic = truth_drone(mission, drone)
    states: list[DroneState] = []
    drone_truth: list[Truth] = []
    beacon_truth: dict[str, list[Truth]] = {}
    last_seq: dict[str, tuple[int, int, int]] = {}
    """beacon -> (first seq, last seq, count)"""
    writers: list[tuple[int, int, bytes]] = []
    """Per state: stamp, seq and payload (span.second_writer)."""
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
                        states.append(state := decode(DroneState, message.data))
                        writers.append((state.stamp_ns, state.seq, message.data))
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
    info.second_writer = second_writer(writers, period_ns)
    return states, drone_truth, beacon_truth, last_seq


def _truth_track(
    stamps: list[int], start: int, drone: list[Truth], beacons: dict[str, list[Truth]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At each of ``stamps`` (ns) the newest truth: (times from ``start`` in seconds,
    drone (n, 3), targets (n, m, 2))."""
    series = [sorted(s, key=lambda t: t.stamp_ns) for s in (drone, *beacons.values())]
    keys = [[t.stamp_ns for t in s] for s in series]

    def at(j: int, stamp: int, dims: int) -> list[float]:
        i = bisect.bisect_right(keys[j], stamp) - 1
        position = series[j][i].position if i >= 0 else ()
        return list(position[:dims]) if len(position) >= dims else [np.nan] * dims

    xyz = np.array([at(0, t, 3) for t in stamps]).reshape(-1, 3)
    targets = np.array([[at(j, t, 2) for j in range(1, len(series))] for t in stamps])
    times = (np.array(stamps) - start) / NS_PER_S
    return times, xyz, targets.reshape(len(stamps), -1, 2)


def _newest(series: list[Truth], until_ns: int) -> Truth | None:
    """The newest truth stamped at or before ``until_ns`` (else the oldest one)."""
    best: Truth | None = None
    for truth in series:
        if truth.stamp_ns <= until_ns and (best is None or truth.stamp_ns >= best.stamp_ns):
            best = truth
    if best is None and series:
        best = min(series, key=lambda t: t.stamp_ns)
    return best
