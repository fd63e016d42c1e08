"""A recording read into plain arrays: :func:`load_mission` -> :class:`MissionData`.

One stream read of the file (the fastest way through it), each message decoded with its
type's validating decoder. A payload that does not decode is counted per topic and
skipped. Foreign topics are skipped and named (``skipped``). Times are seconds of
mission time: a message's own stamp (``stamp_ns``) where it has one, else its log time.
Growing series are kept in :class:`array.array` (8 bytes a value), so an hour of 1000
beacons fits in memory.
"""

from __future__ import annotations

import tomllib
from array import array
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.recording.reading import (
    MISSION,
    MISSION_METADATA,
    RECORDER_METADATA,
    Recording,
    classify_all,
    foreign_note,
    open_recording,
    stream_messages,
)
from groundstation.recording.topics import LivelinessChange
from shared.errors import MessageError, RangecoverError
from shared.keys import chunks_after_prefix
from shared.messages import DroneEstimate, DroneState, LogRecord, RssiSample, Truth, decode
from shared.scenario import Scenario, parse_scenario

_NS = 1e9
Progress = Callable[[int], None]
"""Called with the number of messages read since the last call."""
ProgressFactory = Callable[[int], Progress | None]
"""Called once with the file's message count; returns the progress callback."""


@dataclass
class BeaconSeries:
    """Everything one beacon left in the recording."""

    rssi_t: array[float] = field(default_factory=lambda: array("d"))
    rssi_dbm: array[float] = field(default_factory=lambda: array("d"))
    seq: array[int] = field(default_factory=lambda: array("q"))
    delay_ns: array[int] = field(default_factory=lambda: array("q"))
    """log time − publish time of each RSSI sample (delivery delay to the recorder)."""
    truth_t: array[float] = field(default_factory=lambda: array("d"))
    truth_x: array[float] = field(default_factory=lambda: array("d"))
    truth_y: array[float] = field(default_factory=lambda: array("d"))
    est_t: array[float] = field(default_factory=lambda: array("d"))
    est_range: array[float] = field(default_factory=lambda: array("d"))
    est_x: array[float] = field(default_factory=lambda: array("d"))
    """NaN while the drone had no position estimate."""
    est_y: array[float] = field(default_factory=lambda: array("d"))

    def truth_xy(self) -> np.ndarray:
        return np.column_stack([np.asarray(self.truth_x), np.asarray(self.truth_y)])

    def sorted_truth(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, xy) of the truth samples in time order (stable: ties keep their order)."""
        t = np.asarray(self.truth_t)
        order = np.argsort(t, kind="stable")
        return t[order], self.truth_xy()[order]


@dataclass
class MissionData:
    path: Path
    mission: str
    metadata: dict[str, dict[str, str]]
    scenario: Scenario | None
    scenario_note: str
    messages: int
    drone_id: str | None = None
    state_t: array[float] = field(default_factory=lambda: array("d"))
    state_x: array[float] = field(default_factory=lambda: array("d"))
    state_y: array[float] = field(default_factory=lambda: array("d"))
    state_z: array[float] = field(default_factory=lambda: array("d"))
    state_heading: array[float] = field(default_factory=lambda: array("d"))
    state_max_range: array[float] = field(default_factory=lambda: array("d"))
    state_goal: array[int] = field(default_factory=lambda: array("b"))
    state_mode: list[str] = field(default_factory=list)
    state_confidence: array[float] = field(default_factory=lambda: array("d"))
    """The drone's claimed confidence per state (NaN: none claimed)."""
    truth_drone_t: array[float] = field(default_factory=lambda: array("d"))
    truth_drone_x: array[float] = field(default_factory=lambda: array("d"))
    truth_drone_y: array[float] = field(default_factory=lambda: array("d"))
    truth_drone_z: array[float] = field(default_factory=lambda: array("d"))
    est_t: array[float] = field(default_factory=lambda: array("d"))
    est_radius: array[float] = field(default_factory=lambda: array("d"))
    beacons: dict[str, BeaconSeries] = field(default_factory=dict)
    logs: list[LogRecord] = field(default_factory=list)
    liveliness: list[LivelinessChange] = field(default_factory=list)
    bad_payloads: Counter[str] = field(default_factory=Counter)
    skipped: str | None = None
    """One line naming the foreign topics skipped, if any."""

    @property
    def camera_fov_rad(self) -> float:
        return self.scenario.drone.camera_fov_rad if self.scenario else float(np.pi / 2)

    def beacon(self, ident: str) -> BeaconSeries:
        series = self.beacons.get(ident)
        if series is None:
            series = self.beacons[ident] = BeaconSeries()
        return series

    def has_truth(self) -> bool:
        return any(len(b.truth_t) for b in self.beacons.values())

    def drone_track(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, xyz) of the drone: its true pose when recorded, else its own state."""
        if len(self.truth_drone_t):
            t = np.asarray(self.truth_drone_t)
            xyz = np.column_stack(
                [
                    np.asarray(self.truth_drone_x),
                    np.asarray(self.truth_drone_y),
                    np.asarray(self.truth_drone_z),
                ]
            )
        else:
            t = np.asarray(self.state_t)
            xyz = np.column_stack(
                [np.asarray(self.state_x), np.asarray(self.state_y), np.asarray(self.state_z)]
            )
        order = np.argsort(t, kind="stable")
        return t[order], xyz[order]


class AnalysisError(RangecoverError):
    """A recording cannot be analysed (it reads, but lacks what analysis needs)."""

    def __init__(self, path: Path | str, reason: str) -> None:
        super().__init__(f"{path}: {reason}")


def scenario_of(recording: Recording) -> tuple[Scenario | None, str]:
    """The scenario attached to the recording, parsed; else None and why."""
    for attached in recording.attachments:
        if attached.media_type == "application/toml" or attached.name.endswith(".toml"):
            source = f"{recording.path}:{attached.name}"
            try:
                doc = tomllib.loads(attached.data.decode("utf-8"))
                return parse_scenario(doc, source), f"attached {attached.name}"
            except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
                return None, f"attached scenario {attached.name} unreadable: {exc}"
            except RangecoverError as exc:
                return None, f"attached scenario invalid: {exc}"
    return None, "no scenario attached (camera φ = π/2 assumed)"


def load_mission(path: Path | str, progress_factory: ProgressFactory | None = None) -> MissionData:
    """Read ``path`` (see the module doc); RecordingReadError if it cannot be read."""
    recording = open_recording(path)
    progress = None if progress_factory is None else progress_factory(recording.message_count)
    if recording.mission is None:
        raise AnalysisError(path, "no rangecover mission in this file (no metadata, no topics)")
    scenario, note = scenario_of(recording)
    data = MissionData(
        path=recording.path,
        mission=recording.mission,
        metadata=recording.metadata,
        scenario=scenario,
        scenario_note=note,
        messages=recording.message_count,
    )
    kinds = classify_all(recording)
    data.skipped = foreign_note(recording, kinds)
    handlers: dict[int, Callable[[Any], None]] = {}
    for cid, kind in kinds.items():
        if kind.kind == MISSION and kind.message_type is not None:
            handler = _handler(data, recording.channels[cid].topic, kind.message_type)
            if handler is not None:
                handlers[cid] = handler
    done = 0
    for message in stream_messages(recording):
        done += 1
        if progress is not None and done % 4096 == 0:
            progress(4096)
        handle = handlers.get(message.channel_id)
        if handle is not None:
            handle(message)
    if progress is not None:
        progress(done % 4096)
    return data


def _handler(data: MissionData, topic: str, message_type: type) -> Callable[[Any], None] | None:
    chunks = chunks_after_prefix(data.mission, topic) or []
    bad = data.bad_payloads

    if message_type is RssiSample:
        series = data.beacon(chunks[1])
        append_t, append_dbm = series.rssi_t.append, series.rssi_dbm.append
        append_seq, append_delay = series.seq.append, series.delay_ns.append

        def on_rssi(m: Any) -> None:
            try:
                s = decode(RssiSample, m.data)
            except MessageError:
                bad[topic] += 1
                return
            append_t(s.stamp_ns / _NS)
            append_dbm(s.rssi_dbm)
            append_seq(s.seq)
            append_delay(m.log_time - m.publish_time)

        return on_rssi

    if message_type is DroneState:

        def on_state(m: Any) -> None:
            try:
                s = decode(DroneState, m.data)
            except MessageError:
                bad[topic] += 1
                return
            data.drone_id = s.drone
            data.state_t.append(s.stamp_ns / _NS)
            x, y, z = s.position
            data.state_x.append(x)
            data.state_y.append(y)
            data.state_z.append(z)
            data.state_heading.append(s.heading_rad)
            data.state_max_range.append(np.nan if s.max_range_m is None else s.max_range_m)
            data.state_goal.append(1 if s.goal_reached else 0)
            data.state_mode.append(s.mode)
            data.state_confidence.append(np.nan if s.confidence is None else s.confidence)

        return on_state

    if message_type is DroneEstimate:

        def on_estimate(m: Any) -> None:
            try:
                e = decode(DroneEstimate, m.data)
            except MessageError:
                bad[topic] += 1
                return
            t = e.stamp_ns / _NS
            data.est_t.append(t)
            data.est_radius.append(np.nan if e.radius_m is None else e.radius_m)
            for b in e.beacons:
                series = data.beacon(b.beacon)
                series.est_t.append(t)
                series.est_range.append(b.range_m)
                if b.position is None:
                    series.est_x.append(np.nan)
                    series.est_y.append(np.nan)
                else:
                    series.est_x.append(b.position[0])
                    series.est_y.append(b.position[1])

        return on_estimate

    if message_type is Truth:
        if len(chunks) != 3:
            return None
        if chunks[1] == "beacon":
            series = data.beacon(chunks[2])

            def on_beacon_truth(m: Any) -> None:
                try:
                    tr = decode(Truth, m.data)
                except MessageError:
                    bad[topic] += 1
                    return
                if len(tr.position) < 2:
                    bad[topic] += 1
                    return
                series.truth_t.append(tr.stamp_ns / _NS)
                series.truth_x.append(tr.position[0])
                series.truth_y.append(tr.position[1])

            return on_beacon_truth

        def on_drone_truth(m: Any) -> None:
            try:
                tr = decode(Truth, m.data)
            except MessageError:
                bad[topic] += 1
                return
            if len(tr.position) != 3:
                bad[topic] += 1
                return
            data.truth_drone_t.append(tr.stamp_ns / _NS)
            data.truth_drone_x.append(tr.position[0])
            data.truth_drone_y.append(tr.position[1])
            data.truth_drone_z.append(tr.position[2])

        return on_drone_truth

    if message_type is LogRecord:

        def on_log(m: Any) -> None:
            try:
                data.logs.append(decode(LogRecord, m.data))
            except MessageError:
                bad[topic] += 1

        return on_log

    if message_type is LivelinessChange:

        def on_alive(m: Any) -> None:
            try:
                data.liveliness.append(decode(LivelinessChange, m.data))
            except MessageError:
                bad[topic] += 1

        return on_alive
    return None


def recorder_drops(data: MissionData) -> dict[str, str]:
    return dict(data.metadata.get(RECORDER_METADATA, {}))


def mission_metadata(data: MissionData) -> dict[str, str]:
    return dict(data.metadata.get(MISSION_METADATA, {}))
