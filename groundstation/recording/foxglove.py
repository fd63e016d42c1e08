"""Foxglove views of a mission: channels that Foxglove's panels render, beside the raw
topics.

Pure: :class:`FoxgloveViews` takes decoded messages (with their topic and log time) and
returns the view messages to write; it knows nothing of files or Zenoh.
:class:`FoxgloveSink` wraps a recording sink and writes the views as the raw messages go
by. The messages' shapes are :mod:`groundstation.recording.foxglove_messages`.

Channels (frame ``map`` = the mission's east-north frame; one drone per mission):

==========================  ======================  =====================================
topic                       schema                  what
==========================  ======================  =====================================
``/viz/drone/pose``         foxglove.PoseInFrame    the drone's pose (its DroneState)
``/viz/tf``                 foxglove.FrameTransform ``map`` → ``drone``
``/viz/drone/path``         foxglove.PosesInFrame   the path flown (decimated, ≤ 1 Hz)
``/viz/targets/true``       foxglove.SceneUpdate    true targets (truth/beacon/*) as spheres
``/viz/targets/estimated``  foxglove.SceneUpdate    the drone's estimates as spheres
``/viz/circles``            foxglove.SceneUpdate    camera footprint (radius z·tan(φ/2)),
                                                    optimal circle (Welzl on the truth) and
                                                    the drone's believed circle, line loops
``/viz/coverage``           CoverageView            numbers to plot: max distance, radii
``/viz/log``                foxglove.Log            every process's log lines and liveliness
==========================  ======================  =====================================

Scene updates and the coverage numbers go out at most every ``scene_period_s`` of log
time (the Welzl circle of 1000 targets costs ~3 ms), the path every ``path_period_s``;
pose and transform with every DroneState.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgspec

from groundstation.recording.foxglove_messages import (
    BELIEVED_COLOR,
    DRONE_FRAME,
    ESTIMATE_COLOR,
    FOOTPRINT_COLOR,
    FRAME_TRANSFORM,
    LOG,
    LOG_INFO,
    LOG_WARNING,
    MAP_FRAME,
    NS_PER_S,
    OPTIMAL_COLOR,
    POSE_IN_FRAME,
    POSES_IN_FRAME,
    SCENE_UPDATE,
    TRUE_COLOR,
    footprint_radius,
    foxglove_schema,
    line_loop,
    pose,
    scene_entity,
    scene_update,
    sphere,
    stamp,
    yaw_quaternion,
)
from groundstation.recording.topics import LivelinessChange
from groundstation.recording.writer import (
    RawSchema,
    SchemaSource,
    Sink,
    Wrapper,
    schema_name_and_data,
)
from shared.errors import MessageError
from shared.geometry import smallest_enclosing_circle
from shared.keys import chunks_after_prefix
from shared.messages import DroneEstimate, DroneState, LogRecord, Truth, decode

VIEW_PREFIX = "/viz/"
TOPIC_POSE = "/viz/drone/pose"
TOPIC_TF = "/viz/tf"
TOPIC_PATH = "/viz/drone/path"
TOPIC_TRUE_TARGETS = "/viz/targets/true"
TOPIC_ESTIMATED_TARGETS = "/viz/targets/estimated"
TOPIC_CIRCLES = "/viz/circles"
TOPIC_COVERAGE = "/viz/coverage"
TOPIC_LOG = "/viz/log"
TARGET_SIZE_M = 0.3


def is_view_topic(topic: str) -> bool:
    return topic.startswith(VIEW_PREFIX)


class CoverageView(msgspec.Struct, frozen=True):
    """The numbers of the coverage plot at one instant (m). ``None`` when unknown."""

    timestamp: dict[str, int]
    max_distance_m: float | None
    """Largest true 2D distance from the drone to a target."""
    optimal_radius_m: float | None
    """Welzl's smallest enclosing circle of the true targets."""
    ratio: float | None
    footprint_radius_m: float
    """The camera footprint z·tan(φ/2)."""
    max_range_m: float | None
    """The drone's own largest filtered range."""
    estimated_radius_m: float | None
    covered: bool | None
    """Every true target inside the footprint."""


COVERAGE_SCHEMA = RawSchema(*schema_name_and_data(CoverageView)[::2])


@dataclass(frozen=True)
class View:
    topic: str
    schema: RawSchema
    payload: bytes
    log_time: int


class FoxgloveViews:
    """Turns a mission's messages into Foxglove view messages (see the module doc)."""

    def __init__(
        self,
        mission: str,
        camera_fov_rad: float = math.pi / 2.0,
        *,
        scene_period_s: float = 0.2,
        path_period_s: float = 1.0,
        path_points: int = 1000,
        path_min_step_m: float = 0.05,
    ) -> None:
        self.mission = mission
        self.camera_fov_rad = camera_fov_rad
        self.scene_period_ns = round(scene_period_s * NS_PER_S)
        self.path_period_ns = round(path_period_s * NS_PER_S)
        self.path_points = max(2, path_points)
        self.path_min_step_m = path_min_step_m
        self._truth: dict[str, tuple[float, float]] = {}
        self._truth_dirty = False
        self._optimal: tuple[float, float, float] | None = None
        self._state: DroneState | None = None
        self._estimate: DroneEstimate | None = None
        self._estimate_dirty = False
        self._path: list[tuple[float, float, float, float]] = []
        self._next_scene = 0
        self._next_path = 0

    # -- input ------------------------------------------------------------------------
    def observe(self, topic: str, message: object, log_time: int) -> list[View]:
        """The views that ``message`` (received on ``topic`` at ``log_time``) gives."""
        if isinstance(message, DroneState):
            if self._state is not None and message.stamp_ns < self._state.stamp_ns:
                return []  # recovered late (a cut link): recorded, but the views stay current
            return self._on_state(message, log_time)
        if isinstance(message, Truth):
            chunks = chunks_after_prefix(self.mission, topic)
            if (
                chunks is not None
                and chunks[:2] == ["truth", "beacon"]
                and len(message.position) >= 2
            ):
                self._truth[message.id] = (message.position[0], message.position[1])
                self._truth_dirty = True
            return []
        if isinstance(message, DroneEstimate):
            if self._estimate is not None and message.stamp_ns < self._estimate.stamp_ns:
                return []
            self._estimate = message
            self._estimate_dirty = True
            return []
        if isinstance(message, LogRecord):
            return [
                self._log(
                    log_time,
                    message.stamp_ns,
                    message.level,
                    message.message,
                    f"{message.role}/{message.id}",
                    message.file,
                    message.line,
                )
            ]
        if isinstance(message, LivelinessChange):
            what = "up" if message.alive else "gone"
            level = LOG_INFO if message.alive else LOG_WARNING
            return [
                self._log(
                    log_time,
                    message.stamp_ns,
                    level,
                    f"{message.role} {message.id} {what}",
                    "liveliness",
                    "",
                    0,
                )
            ]
        return []

    # -- views ------------------------------------------------------------------------
    def _on_state(self, state: DroneState, log_time: int) -> list[View]:
        self._state = state
        x, y, z = state.position
        q = yaw_quaternion(state.heading_rad)
        t = stamp(state.stamp_ns)
        views = [
            self._view(
                TOPIC_POSE,
                POSE_IN_FRAME,
                log_time,
                {"timestamp": t, "frame_id": MAP_FRAME, "pose": pose(x, y, z, q)},
            ),
            self._view(
                TOPIC_TF,
                FRAME_TRANSFORM,
                log_time,
                {
                    "timestamp": t,
                    "parent_frame_id": MAP_FRAME,
                    "child_frame_id": DRONE_FRAME,
                    "translation": {"x": x, "y": y, "z": z},
                    "rotation": q,
                },
            ),
        ]
        self._extend_path(x, y, z, state.heading_rad)
        if log_time >= self._next_path:
            self._next_path = log_time + self.path_period_ns
            poses = [pose(px, py, pz, yaw_quaternion(ph)) for px, py, pz, ph in self._path]
            views.append(
                self._view(
                    TOPIC_PATH,
                    POSES_IN_FRAME,
                    log_time,
                    {"timestamp": t, "frame_id": MAP_FRAME, "poses": poses},
                )
            )
        if log_time >= self._next_scene:
            self._next_scene = log_time + self.scene_period_ns
            views.extend(self._scene(state, log_time))
        return views

    def _extend_path(self, x: float, y: float, z: float, heading: float) -> None:
        if self._path:
            lx, ly, lz, _ = self._path[-1]
            if math.hypot(x - lx, y - ly, z - lz) < self.path_min_step_m:
                return
        self._path.append((x, y, z, heading))
        if len(self._path) > self.path_points:
            last = self._path[-1]
            self._path = self._path[::2]
            if self._path[-1] is not last:
                self._path.append(last)

    def optimal_circle(self) -> tuple[float, float, float] | None:
        if self._truth_dirty:
            self._truth_dirty = False
            c = smallest_enclosing_circle(list(self._truth.values()))
            self._optimal = (c.x, c.y, c.r)
        return self._optimal if self._truth else None

    def _scene(self, state: DroneState, log_time: int) -> list[View]:
        t_ns = state.stamp_ns
        x, y, z = state.position
        foot = footprint_radius(z, self.camera_fov_rad)
        views: list[View] = []
        optimal = self.optimal_circle()
        if self._truth:
            balls = [
                sphere(tx, ty, 0.0, TARGET_SIZE_M, TRUE_COLOR) for tx, ty in self._truth.values()
            ]
            views.append(
                self._view(
                    TOPIC_TRUE_TARGETS,
                    SCENE_UPDATE,
                    log_time,
                    scene_update([scene_entity("targets/true", t_ns, spheres=balls)]),
                )
            )
        estimate = self._estimate
        if estimate is not None and self._estimate_dirty:
            self._estimate_dirty = False
            balls = [
                sphere(b.position[0], b.position[1], 0.0, TARGET_SIZE_M, ESTIMATE_COLOR)
                for b in estimate.beacons
                if b.position is not None
            ]
            views.append(
                self._view(
                    TOPIC_ESTIMATED_TARGETS,
                    SCENE_UPDATE,
                    log_time,
                    scene_update(
                        [scene_entity("targets/estimated", estimate.stamp_ns, spheres=balls)]
                    ),
                )
            )
        entities = self._circles(t_ns, x, y, foot, optimal)
        views.append(self._view(TOPIC_CIRCLES, SCENE_UPDATE, log_time, scene_update(entities)))
        views.append(self._coverage(state, foot, optimal, log_time))
        return views

    def _circles(
        self, t_ns: int, x: float, y: float, foot: float, optimal: tuple[float, float, float] | None
    ) -> list[dict[str, Any]]:
        """The footprint, optimal and believed circles as line-loop entities."""
        estimate = self._estimate
        entities = [
            scene_entity(
                "circles/footprint",
                t_ns,
                lines=[line_loop(x, y, foot, FOOTPRINT_COLOR)],
                metadata={"radius_m": f"{foot:.3f}"},
            )
        ]
        if optimal is not None:
            ox, oy, orad = optimal
            entities.append(
                scene_entity(
                    "circles/optimal",
                    t_ns,
                    lines=[line_loop(ox, oy, orad, OPTIMAL_COLOR)],
                    metadata={"radius_m": f"{orad:.3f}"},
                )
            )
        if estimate is not None and estimate.center is not None and estimate.radius_m is not None:
            cx, cy = estimate.center
            entities.append(
                scene_entity(
                    "circles/believed",
                    estimate.stamp_ns,
                    lines=[line_loop(cx, cy, estimate.radius_m, BELIEVED_COLOR)],
                )
            )
        return entities

    def _coverage(
        self,
        state: DroneState,
        foot: float,
        optimal: tuple[float, float, float] | None,
        log_time: int,
    ) -> View:
        x, y, _z = state.position
        max_distance: float | None = None
        covered: bool | None = None
        if self._truth:
            max_distance = max(math.hypot(tx - x, ty - y) for tx, ty in self._truth.values())
            covered = max_distance <= foot * (1 + 1e-9)
        radius = None if optimal is None else optimal[2]
        ratio = (
            None if radius is None or radius <= 0 or max_distance is None else max_distance / radius
        )
        estimate = self._estimate
        view = CoverageView(
            timestamp=stamp(state.stamp_ns),
            max_distance_m=max_distance,
            optimal_radius_m=radius,
            ratio=ratio,
            footprint_radius_m=foot,
            max_range_m=state.max_range_m,
            estimated_radius_m=None if estimate is None else estimate.radius_m,
            covered=covered,
        )
        return View(TOPIC_COVERAGE, COVERAGE_SCHEMA, msgspec.json.encode(view), log_time)

    def _log(
        self, log_time: int, t_ns: int, level: int, message: str, name: str, file: str, line: int
    ) -> View:
        return self._view(
            TOPIC_LOG,
            LOG,
            log_time,
            {
                "timestamp": stamp(t_ns),
                "level": level,
                "message": message,
                "name": name,
                "file": file,
                "line": line,
            },
        )

    @staticmethod
    def _view(topic: str, schema: str, log_time: int, doc: dict[str, Any]) -> View:
        return View(topic, foxglove_schema(schema), msgspec.json.encode(doc), log_time)


VIEWED_TYPES: tuple[type[msgspec.Struct], ...] = (
    DroneState,
    DroneEstimate,
    Truth,
    LogRecord,
    LivelinessChange,
)


class FoxgloveSink(Wrapper):
    """A sink that writes every message to ``inner`` and, beside it, its Foxglove views.

    Only the types that have views are decoded again (not the RSSI samples, the bulk).
    """

    def __init__(self, inner: Sink, views: FoxgloveViews) -> None:
        super().__init__(inner)
        self.views = views

    def write(
        self,
        topic: str,
        schema_type: SchemaSource,
        payload: bytes,
        log_time: int,
        publish_time: int,
    ) -> None:
        super().write(topic, schema_type, payload, log_time, publish_time)
        if schema_type in VIEWED_TYPES:
            assert isinstance(schema_type, type)
            try:
                message = decode(schema_type, payload)
            except MessageError:
                return  # the recorder validated it; a view is never worth a crash
            for view in self.views.observe(topic, message, log_time):
                self.inner.write(
                    view.topic, view.schema, view.payload, view.log_time, view.log_time
                )
