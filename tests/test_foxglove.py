"""Foxglove views: exact schemas, messages valid against them, the right geometry, and a
layout that points at channels that exist."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from groundstation.recording import foxglove as fx
from groundstation.recording.foxglove_messages import FOXGLOVE_SCHEMAS
from groundstation.recording.reading import open_recording
from groundstation.recording.topics import LivelinessChange
from groundstation.recording.writer import McapSink
from shared.geometry import smallest_enclosing_circle
from shared.messages import DroneState, LogRecord, RssiSample, Truth, encode
from tests.synthetic import write_mission

pytestmark = pytest.mark.pure

ROOT = Path(__file__).resolve().parent.parent
SCHEMA_DIR = ROOT / "groundstation" / "recording" / "foxglove_schemas"
LAYOUT = ROOT / "foxglove" / "rangecover-layout.json"


# -- a small JSON Schema checker (the subset Foxglove's schemas use) -------------------
def violations(value: Any, schema: dict[str, Any], where: str = "$") -> list[str]:
    out: list[str] = []
    if "oneOf" in schema:
        consts = [o.get("const") for o in schema["oneOf"]]
        if value not in consts:
            out.append(f"{where}: {value!r} not one of {consts}")
        return out
    kind = schema.get("type")
    checks = {
        "object": lambda v: isinstance(v, dict),
        "array": lambda v: isinstance(v, list),
        "string": lambda v: isinstance(v, str),
        "boolean": lambda v: isinstance(v, bool),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    }
    if kind is not None and not checks[kind](value):
        return [f"{where}: {value!r} is not {kind}"]
    if isinstance(value, int | float) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            out.append(f"{where}: {value} < {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            out.append(f"{where}: {value} > {schema['maximum']}")
        if not math.isfinite(value):
            out.append(f"{where}: not finite")
    if isinstance(value, dict):
        for name in schema.get("required", []):
            if name not in value:
                out.append(f"{where}: missing {name}")
        for name, sub in schema.get("properties", {}).items():
            if name in value:
                out += violations(value[name], sub, f"{where}.{name}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            out += violations(item, schema["items"], f"{where}[{i}]")
    return out


def load_schema(name: str) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(fx.foxglove_schema(name).data)
    return doc


@pytest.mark.parametrize("name", FOXGLOVE_SCHEMAS)
def test_packaged_schemas_are_foxglove_files_named_by_their_title(name: str) -> None:
    raw = fx.foxglove_schema(name)
    assert raw.data == (SCHEMA_DIR / f"{name}.json").read_bytes()
    assert json.loads(raw.data)["title"] == name
    assert (SCHEMA_DIR / "LICENSE").read_text().startswith("MIT License")


def test_unknown_schema_name_is_refused() -> None:
    with pytest.raises(KeyError, match="known"):
        fx.foxglove_schema("foxglove.Nope")


def test_every_view_message_of_a_recording_is_valid(tmp_path: Path) -> None:
    path = write_mission(tmp_path / "syn.mcap")
    rec = open_recording(path)
    views = {c.topic: rec.schema_of(c) for c in rec.channels.values() if fx.is_view_topic(c.topic)}
    assert set(views) == {
        fx.TOPIC_POSE,
        fx.TOPIC_TF,
        fx.TOPIC_PATH,
        fx.TOPIC_TRUE_TARGETS,
        fx.TOPIC_ESTIMATED_TARGETS,
        fx.TOPIC_CIRCLES,
        fx.TOPIC_COVERAGE,
        fx.TOPIC_LOG,
    }
    for topic, schema in views.items():
        assert schema is not None and schema.encoding == "jsonschema"
        if topic != fx.TOPIC_COVERAGE:
            assert schema.name in FOXGLOVE_SCHEMAS
            assert schema.data == fx.foxglove_schema(schema.name).data
    counted = 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=sorted(views)):
            doc = json.loads(message.data)
            if schema.name in FOXGLOVE_SCHEMAS:
                assert violations(doc, load_schema(schema.name)) == [], channel.topic
                counted += 1
    assert counted > 500


def state(t_ns: int, xyz: tuple[float, float, float], heading: float = 0.0) -> DroneState:
    return DroneState(
        drone="d1",
        seq=0,
        stamp_ns=t_ns,
        position=xyz,
        heading_rad=heading,
        speed_mps=0.0,
        mode="NAVIGATING",
        max_range_m=4.0,
    )


def docs(views: list[fx.View], topic: str) -> list[dict[str, Any]]:
    return [json.loads(v.payload) for v in views if v.topic == topic]


def test_pose_transform_footprint_and_optimal_circle() -> None:
    views = fx.FoxgloveViews("m", camera_fov_rad=math.radians(60))
    targets = {"a": (0.0, 0.0), "b": (4.0, 0.0), "c": (1.0, 3.0)}
    for ident, xy in targets.items():
        assert views.observe(f"rangecover/m/truth/beacon/{ident}", Truth(ident, 0, xy), 0) == []
    out = views.observe(
        "rangecover/m/drone/d1/state", state(1_500_000_000, (1.0, 2.0, 3.0), math.pi / 2), 7
    )
    assert all(v.log_time == 7 for v in out)
    (pose,) = docs(out, fx.TOPIC_POSE)
    assert pose["frame_id"] == "map"
    assert pose["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert pose["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    q = pose["pose"]["orientation"]
    assert q["z"] == pytest.approx(math.sqrt(0.5)) and q["w"] == pytest.approx(math.sqrt(0.5))
    (tf,) = docs(out, fx.TOPIC_TF)
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "drone")
    (circles,) = docs(out, fx.TOPIC_CIRCLES)
    by_id = {e["id"]: e for e in circles["entities"]}
    foot = by_id["circles/footprint"]["lines"][0]
    assert foot["type"] == 1  # LINE_LOOP
    radii = [math.hypot(p["x"] - 1.0, p["y"] - 2.0) for p in foot["points"]]
    assert radii == pytest.approx([3.0 * math.tan(math.radians(30))] * len(radii))
    c = smallest_enclosing_circle(list(targets.values()))
    opt = by_id["circles/optimal"]["lines"][0]["points"]
    assert [math.hypot(p["x"] - c.x, p["y"] - c.y) for p in opt] == pytest.approx([c.r] * len(opt))
    (spheres,) = docs(out, fx.TOPIC_TRUE_TARGETS)
    centres = {
        (s["pose"]["position"]["x"], s["pose"]["position"]["y"])
        for s in spheres["entities"][0]["spheres"]
    }
    assert centres == set(targets.values())
    (coverage,) = docs(out, fx.TOPIC_COVERAGE)
    far = max(math.hypot(x - 1.0, y - 2.0) for x, y in targets.values())
    assert coverage["max_distance_m"] == pytest.approx(far)
    assert coverage["optimal_radius_m"] == pytest.approx(c.r)
    assert coverage["ratio"] == pytest.approx(far / c.r)


def test_scene_and_path_are_throttled_and_the_path_stays_bounded() -> None:
    views = fx.FoxgloveViews("m", path_points=100)
    scenes = paths = 0
    newest: dict[str, Any] = {}
    for k in range(3000):  # 300 s at 10 Hz, moving 0.1 m a step
        t = k * 100_000_000
        out = views.observe("rangecover/m/drone/d1/state", state(t, (0.1 * k, 0.0, 5.0)), t)
        scenes += len(docs(out, fx.TOPIC_CIRCLES))
        got = docs(out, fx.TOPIC_PATH)
        paths += len(got)
        if got:
            assert len(got[0]["poses"]) <= 101
            newest = got[0]
    assert scenes == 1500  # every 0.2 s
    assert paths == 300  # every 1 s
    assert newest["poses"][-1]["position"]["x"] == pytest.approx(299.0)  # at t = 299 s
    assert newest["poses"][0]["position"]["x"] == 0.0


def test_a_state_recovered_late_is_not_drawn_over_the_newest() -> None:
    """After a cut link the recorder fetches the drone's missed states from its cache:
    they arrive after newer ones. They are recorded, but the live views stay current."""
    views = fx.FoxgloveViews("m")
    topic = "rangecover/m/drone/d1/state"
    assert docs(views.observe(topic, state(10_000_000_000, (5.0, 5.0, 5.0)), 1), fx.TOPIC_POSE)
    assert views.observe(topic, state(4_000_000_000, (1.0, 1.0, 5.0)), 2) == []
    (pose,) = docs(views.observe(topic, state(10_100_000_000, (5.1, 5.0, 5.0)), 3), fx.TOPIC_POSE)
    assert pose["pose"]["position"]["x"] == 5.1


def test_logs_and_liveliness_become_foxglove_logs() -> None:
    views = fx.FoxgloveViews("m")
    record = LogRecord(
        role="beacon", id="b3", stamp_ns=2_000_000_001, level=3, message="late", file="n.py", line=9
    )
    (view,) = views.observe("rangecover/m/log/beacon/b3", record, 5)
    doc = json.loads(view.payload)
    assert view.schema.name == "foxglove.Log"
    assert doc == {
        "timestamp": {"sec": 2, "nsec": 1},
        "level": 3,
        "message": "late",
        "name": "beacon/b3",
        "file": "n.py",
        "line": 9,
    }
    assert violations(doc, load_schema("foxglove.Log")) == []
    gone = LivelinessChange(role="beacon", id="b3", alive=False, stamp_ns=9)
    (view,) = views.observe("rangecover/m/alive/beacon/b3", gone, 9)
    assert json.loads(view.payload)["message"] == "beacon b3 gone"


def test_the_sink_decodes_only_what_has_views(tmp_path: Path) -> None:
    inner = McapSink(tmp_path / "v.mcap", flush_interval_s=None)
    with fx.FoxgloveSink(inner, fx.FoxgloveViews("m")) as sink:
        for seq in range(100):
            payload = encode(RssiSample(beacon="b1", seq=seq, stamp_ns=seq, rssi_dbm=-50.0))
            sink.write("rangecover/m/beacon/b1/rssi", RssiSample, payload, seq, seq)
        assert sink.messages == 100
        sink.write(
            "rangecover/m/drone/d1/state", DroneState, encode(state(0, (0.0, 0.0, 5.0))), 0, 0
        )
        assert sink.messages > 101
        sink.write("rangecover/m/drone/d1/state", DroneState, b"{not json", 1, 1)  # no crash


def test_the_layout_opens_the_3d_plot_and_log_panels_on_real_channels() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    kinds = {leaf.split("!")[0] for leaf in leaves(layout["layout"])}
    assert kinds == {"3D", "Plot", "RosOut"}
    topics = {v for k, v in vars(fx).items() if k.startswith("TOPIC_")}
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= topics
    assert three_d["followTf"] == fx.MAP_FRAME
    plot = next(v for k, v in panels.items() if k.startswith("Plot!"))
    fields = set(fx.CoverageView.__struct_fields__)
    for path in plot["paths"]:
        topic, field = path["value"].split(".", 1)
        assert topic == fx.TOPIC_COVERAGE and field in fields
    assert {p["value"].split(".")[1] for p in plot["paths"]} >= {
        "max_distance_m",
        "optimal_radius_m",
    }
    log = next(v for k, v in panels.items() if k.startswith("RosOut!"))
    assert log["topicToRender"] == fx.TOPIC_LOG
