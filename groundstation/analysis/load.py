"""A recording read into plain arrays: :func:`load_mission` -> :class:`MissionData`.

One stream read of the file (the fastest way through it), each message decoded with its
type's validating decoder. A payload that does not decode is counted per topic and
skipped. Foreign topics are skipped and named (``skipped``). Times are seconds of
mission time: a message's own stamp (``stamp_ns``) where it has one, else its log time.
Growing series are kept in :class:`array.array` (8 bytes a value), so an hour of 1000
beacons fits in memory.
"""

from __future__ import annotations

import json
import tomllib
from array import array
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.recording.metadata import OVERRIDES_KEY
from groundstation.recording.reading import (
    MISSION,
    MISSION_METADATA,
    RECORDER_METADATA,
    IndexedRecording,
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
    state_ns: array[int] = field(default_factory=lambda: array("q"))
    state_x: array[float] = field(default_factory=lambda: array("d"))
    state_y: array[float] = field(default_factory=lambda: array("d"))
    state_z: array[float] = field(default_factory=lambda: array("d"))
    state_heading: array[float] = field(default_factory=lambda: array("d"))
    state_max_range: array[float] = field(default_factory=lambda: array("d"))
    state_goal: array[int] = field(default_factory=lambda: array("b"))
    state_mode: list[str] = field(default_factory=list)
    state_ids: list[tuple[int, int, bytes]] = field(default_factory=list)
    """Per state: stamp, seq and payload (span.second_writer)."""
    state_dropped: array[int] = field(default_factory=lambda: array("q"))
    """Inputs the drone had dropped so far (all reasons), per state."""
    state_stale: array[int] = field(default_factory=lambda: array("q"))
    """Control ticks held for stale RSSI so far, per state."""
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
    parts: tuple[Path, ...] = ()
    """The files read, in order (several: the parts of a split recording)."""

    @property
    def camera_fov_rad(self) -> float:
        return self.scenario.drone.camera_fov_rad if self.scenario else float(np.pi / 2)

    def beacon(self, ident: str) -> BeaconSeries:
        series = self.beacons.get(ident)
        if series is None:
            series = self.beacons[ident] = BeaconSeries()
        return series

    @property
    def state_t(self) -> np.ndarray:
        """Stamps of the drone's states in seconds of mission time (as recorded)."""
        return np.asarray(self.state_ns, dtype=float) / _NS

    def add_state(self, s: DroneState, payload: bytes) -> None:
        """State ``s``, recorded as ``payload``."""
        self.drone_id = s.drone
        self.state_ns.append(s.stamp_ns)
        self.state_ids.append((s.stamp_ns, s.seq, payload))
        x, y, z = s.position
        self.state_x.append(x)
        self.state_y.append(y)
        self.state_z.append(z)
        self.state_heading.append(s.heading_rad)
        self.state_max_range.append(np.nan if s.max_range_m is None else s.max_range_m)
        self.state_goal.append(1 if s.goal_reached else 0)
        self.state_mode.append(s.mode)
        self.state_dropped.append(sum(s.dropped.values()))
        self.state_stale.append(s.dropped.get("tick/stale", 0))
        self.state_confidence.append(np.nan if s.confidence is None else s.confidence)

    def add_estimate(self, e: DroneEstimate) -> None:
        t = e.stamp_ns / _NS
        self.est_t.append(t)
        self.est_radius.append(np.nan if e.radius_m is None else e.radius_m)
        for b in e.beacons:
            series = self.beacon(b.beacon)
            series.est_t.append(t)
            series.est_range.append(b.range_m)
            x, y = (np.nan, np.nan) if b.position is None else b.position
            series.est_x.append(x)
            series.est_y.append(y)

    def add_drone_truth(self, tr: Truth) -> bool:
        if len(tr.position) != 3:
            return False
        self.truth_drone_t.append(tr.stamp_ns / _NS)
        self.truth_drone_x.append(tr.position[0])
        self.truth_drone_y.append(tr.position[1])
        self.truth_drone_z.append(tr.position[2])
        return True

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


def recorded_overrides(metadata: dict[str, dict[str, str]]) -> dict[str, str]:
    """The flags that changed the mission (``--strategy``, ``--seed``, …) as recorded."""
    text = metadata.get(MISSION_METADATA, {}).get(OVERRIDES_KEY)
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return {}
    return {str(k): str(v) for k, v in value.items()} if isinstance(value, dict) else {}


def scenario_of(recording: IndexedRecording) -> tuple[Scenario | None, str]:
    """The scenario attached to the recording, parsed, with the recorded seed override;
    else None and why."""
    seed = recorded_overrides(recording.metadata).get("seed")
    for attached in recording.attachments:
        if attached.media_type == "application/toml" or attached.name.endswith(".toml"):
            source = f"{recording.path}:{attached.name}"
            try:
                doc = tomllib.loads(attached.data.decode("utf-8"))
                scenario = parse_scenario(doc, source)
                if seed is not None and seed.lstrip("-").isdigit():
                    scenario = scenario.with_seed(int(seed))
                return scenario, f"attached {attached.name}"
            except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
                return None, f"attached scenario {attached.name} unreadable: {exc}"
            except RangecoverError as exc:
                return None, f"attached scenario invalid: {exc}"
    return None, "no scenario attached (camera φ = π/2 assumed)"


def load_mission(
    path: Path | str | Sequence[Path], progress_factory: ProgressFactory | None = None
) -> MissionData:
    """Read ``path`` (see the module doc), or the parts of one split recording in order
    (one mission: metadata merged, later parts' records win); RecordingReadError if a
    file cannot be read."""
    paths = [Path(path)] if isinstance(path, str | Path) else [Path(p) for p in path]
    parts = [open_recording(p) for p in paths]
    first = parts[0]
    total = sum(r.message_count for r in parts)
    progress = None if progress_factory is None else progress_factory(total)
    if first.mission is None:
        raise AnalysisError(paths[0], "no rangecover mission in this file (no metadata, no topics)")
    scenario, note = scenario_of(first)
    metadata: dict[str, dict[str, str]] = {}
    for r in parts:
        for name, record in r.metadata.items():
            metadata.setdefault(name, {}).update(record)
    data = MissionData(
        path=first.path,
        mission=first.mission,
        metadata=metadata,
        scenario=scenario,
        scenario_note=note,
        messages=total,
        parts=tuple(r.path for r in parts),
    )
    notes = []
    done = 0
    for recording in parts:
        kinds = classify_all(recording)
        if (foreign := foreign_note(recording, kinds)) is not None:
            notes.append(foreign)
        handlers: dict[int, Callable[[Any], None]] = {}
        for cid, kind in kinds.items():
            if kind.kind == MISSION and kind.message_type is not None:
                handler = _handler(data, recording.channels[cid].topic, kind.message_type)
                if handler is not None:
                    handlers[cid] = handler
        for message in stream_messages(recording):
            done += 1
            if progress is not None and done % 4096 == 0:
                progress(4096)
            handle = handlers.get(message.channel_id)
            if handle is not None:
                handle(message)
    data.skipped = "; ".join(dict.fromkeys(notes)) or None
    if progress is not None:
        progress(done % 4096)
    return data


Fold = Callable[[Any, Any], bool | None]
"""Takes a decoded message and its MCAP record; returns False if it is unusable."""


def _counted(
    bad: Counter[str], topic: str, message_type: type, fold: Fold
) -> Callable[[Any], None]:
    """Decode each record's payload as ``message_type`` and fold it in; a payload that does
    not decode, or that ``fold`` rejects, is counted in ``bad[topic]``."""

    def handle(m: Any) -> None:
        try:
            value: Any = decode(message_type, m.data)
        except MessageError:
            bad[topic] += 1
            return
        if fold(value, m) is False:
            bad[topic] += 1

    return handle


def _handler(data: MissionData, topic: str, message_type: type) -> Callable[[Any], None] | None:
    chunks = chunks_after_prefix(data.mission, topic) or []
    fold = _fold_for(data, chunks, message_type)
    return None if fold is None else _counted(data.bad_payloads, topic, message_type, fold)


def _fold_for(data: MissionData, chunks: list[str], message_type: type) -> Fold | None:
    if message_type is RssiSample:
        return _rssi_fold(data.beacon(chunks[1]))
    if message_type is DroneState:
        return lambda s, m: data.add_state(s, m.data)
    if message_type is DroneEstimate:
        return lambda e, _m: data.add_estimate(e)
    if message_type is Truth and len(chunks) == 3:
        if chunks[1] == "beacon":
            return _beacon_truth_fold(data.beacon(chunks[2]))
        return lambda tr, _m: data.add_drone_truth(tr)
    if message_type is LogRecord:
        return lambda r, _m: data.logs.append(r)
    if message_type is LivelinessChange:
        return lambda c, _m: data.liveliness.append(c)
    return None


def _rssi_fold(series: BeaconSeries) -> Fold:
    append_t, append_dbm = series.rssi_t.append, series.rssi_dbm.append
    append_seq, append_delay = series.seq.append, series.delay_ns.append

    def fold(s: RssiSample, m: Any) -> None:
        append_t(s.stamp_ns / _NS)
        append_dbm(s.rssi_dbm)
        append_seq(s.seq)
        append_delay(m.log_time - m.publish_time)

    return fold


def _beacon_truth_fold(series: BeaconSeries) -> Fold:
    def fold(tr: Truth, _m: Any) -> bool:
        if len(tr.position) < 2:
            return False
        series.truth_t.append(tr.stamp_ns / _NS)
        series.truth_x.append(tr.position[0])
        series.truth_y.append(tr.position[1])
        return True

    return fold


def recorder_drops(data: MissionData) -> dict[str, str]:
    return dict(data.metadata.get(RECORDER_METADATA, {}))


def mission_metadata(data: MissionData) -> dict[str, str]:
    return dict(data.metadata.get(MISSION_METADATA, {}))
