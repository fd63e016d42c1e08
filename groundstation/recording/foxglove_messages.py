"""Foxglove's message shapes: its schema names and JSON Schema files, and the JSON
documents its panels render (stamps, poses, colours, line loops, spheres, scene entities).

The schemas are Foxglove's own files (``foxglove_schemas/``, MIT, copied verbatim:
Foxglove renders a channel only when its schema name is exactly the file's title), loaded
with :mod:`importlib.resources`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import cache
from importlib import resources
from typing import Any

from groundstation.recording.writer import RawSchema

POSE_IN_FRAME = "foxglove.PoseInFrame"
POSES_IN_FRAME = "foxglove.PosesInFrame"
FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_UPDATE = "foxglove.SceneUpdate"
LOG = "foxglove.Log"
FOXGLOVE_SCHEMAS = (POSE_IN_FRAME, POSES_IN_FRAME, FRAME_TRANSFORM, SCENE_UPDATE, LOG)

MAP_FRAME = "map"
DRONE_FRAME = "drone"

NS_PER_S = 1_000_000_000
LINE_LOOP = 1
LOG_INFO = 2
LOG_WARNING = 3
CIRCLE_SEGMENTS = 72


@cache
def foxglove_schema(name: str) -> RawSchema:
    """Foxglove's JSON Schema ``name`` (e.g. ``foxglove.Log``), byte for byte."""
    if name not in FOXGLOVE_SCHEMAS:
        raise KeyError(f"no Foxglove schema {name!r}; known: {', '.join(FOXGLOVE_SCHEMAS)}")
    files = resources.files("groundstation.recording") / "foxglove_schemas"
    data = (files / f"{name}.json").read_bytes()
    return RawSchema(name=name, data=data)


def stamp(ns: int) -> dict[str, int]:
    ns = max(0, ns)
    return {"sec": ns // NS_PER_S, "nsec": ns % NS_PER_S}


def yaw_quaternion(heading_rad: float) -> dict[str, float]:
    half = 0.5 * heading_rad
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def pose(x: float, y: float, z: float, q: dict[str, float] = _IDENTITY) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": q}


def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def circle_points(x: float, y: float, r: float, z: float = 0.0) -> list[dict[str, float]]:
    n = CIRCLE_SEGMENTS
    return [
        {
            "x": x + r * math.cos(2 * math.pi * k / n),
            "y": y + r * math.sin(2 * math.pi * k / n),
            "z": z,
        }
        for k in range(n)
    ]


def line_loop(
    x: float, y: float, r: float, color: dict[str, float], thickness: float = 0.05
) -> dict[str, Any]:
    return {
        "type": LINE_LOOP,
        "pose": pose(0.0, 0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": False,
        "points": circle_points(x, y, r),
        "color": color,
        "colors": [],
        "indices": [],
    }


def sphere(x: float, y: float, z: float, size: float, color: dict[str, float]) -> dict[str, Any]:
    return {"pose": pose(x, y, z), "size": {"x": size, "y": size, "z": size}, "color": color}


def scene_entity(
    ident: str,
    t_ns: int,
    *,
    spheres: Iterable[dict[str, Any]] = (),
    lines: Iterable[dict[str, Any]] = (),
    metadata: dict[str, str] | None = None,
) -> dict[str, Any]:
    return {
        "timestamp": stamp(t_ns),
        "frame_id": MAP_FRAME,
        "id": ident,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
        "arrows": [],
        "cubes": [],
        "spheres": list(spheres),
        "cylinders": [],
        "lines": list(lines),
        "triangles": [],
        "texts": [],
        "models": [],
    }


def scene_update(entities: Iterable[dict[str, Any]]) -> dict[str, Any]:
    return {"deletions": [], "entities": list(entities)}


def footprint_radius(z: float, camera_fov_rad: float) -> float:
    return max(z, 0.0) * math.tan(0.5 * camera_fov_rad)


TRUE_COLOR = color(0.1, 0.7, 0.2)
ESTIMATE_COLOR = color(0.95, 0.55, 0.1, 0.8)
FOOTPRINT_COLOR = color(0.2, 0.5, 1.0)
OPTIMAL_COLOR = color(0.9, 0.1, 0.1)
BELIEVED_COLOR = color(0.95, 0.55, 0.1, 0.6)
