"""Our recordings read by a reader we did not write: Foxglove's ``@mcap/core`` (with
``@mcap/support`` and ``@mcap/nodejs``) under node, from tests/js (``npm ci --prefix
tests/js`` installs it). Schemas, channels and message counts must equal what the
Python reader sees; the Foxglove channels must carry the exact schema names; a
recovered file must open in its indexed reader, and its stream reader must recover
from a truncated file exactly the messages our ``recover`` does."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from groundstation.recording import foxglove as fx
from groundstation.recording.reading import open_recording, stream_messages
from groundstation.recording.recover import recover
from tests.synthetic import write_mission

JS = Path(__file__).resolve().parent / "js"
NODE = shutil.which("node")

pytestmark = [
    pytest.mark.skipif(NODE is None, reason="node is not installed"),
    pytest.mark.skipif(
        not (JS / "node_modules" / "@mcap" / "core").is_dir(),
        reason="tests/js/node_modules is absent: run `npm ci --prefix tests/js`",
    ),
    pytest.mark.timeout(120),
]


def read_js(path: Path, *, stream: bool = False) -> dict[str, Any]:
    assert NODE is not None
    argv = [NODE, str(JS / "read_mcap.mjs"), *(["--stream"] if stream else []), str(path)]
    result = subprocess.run(argv, capture_output=True, text=True, timeout=100, cwd=JS)
    assert result.returncode == 0, result.stderr
    doc: dict[str, Any] = json.loads(result.stdout)
    return doc


def python_view(path: Path) -> dict[str, Any]:
    rec = open_recording(path)
    counts = Counter(str(m.channel_id) for m in stream_messages(rec))
    return {
        "schemas": sorted(
            (s.id, s.name, s.encoding, s.data.decode()) for s in rec.schemas.values()
        ),
        "channels": sorted(
            (c.id, c.topic, c.message_encoding, c.schema_id) for c in rec.channels.values()
        ),
        "messages": dict(counts),
        "total": rec.message_count,
        "metadata": sorted(rec.metadata),
        "attachments": [a.name for a in rec.attachments],
    }


def js_view(doc: dict[str, Any]) -> dict[str, Any]:
    return {
        "schemas": sorted((s["id"], s["name"], s["encoding"], s["data"]) for s in doc["schemas"]),
        "channels": sorted(
            (c["id"], c["topic"], c["messageEncoding"], c["schemaId"]) for c in doc["channels"]
        ),
        "messages": doc["messages"],
        "total": sum(doc["messages"].values()),
        "metadata": sorted(doc.get("metadata", [])),
        "attachments": doc.get("attachments", []),
    }


def test_foxglove_reader_sees_what_the_python_reader_sees(tmp_path: Path) -> None:
    path = write_mission(tmp_path / "syn.mcap")
    doc = read_js(path)
    assert doc["library"] == "rangecover recorder"
    assert doc["notJson"] == 0 and doc["json"] == doc["statisticsMessageCount"]
    ours = python_view(path)
    theirs = js_view(doc)
    assert theirs == ours
    names = {
        c["topic"]: s["name"]
        for c in doc["channels"]
        for s in doc["schemas"]
        if s["id"] == c["schemaId"]
    }
    assert names[fx.TOPIC_POSE] == "foxglove.PoseInFrame"
    assert names[fx.TOPIC_TF] == "foxglove.FrameTransform"
    assert names[fx.TOPIC_PATH] == "foxglove.PosesInFrame"
    assert names[fx.TOPIC_TRUE_TARGETS] == "foxglove.SceneUpdate"
    assert names[fx.TOPIC_ESTIMATED_TARGETS] == "foxglove.SceneUpdate"
    assert names[fx.TOPIC_CIRCLES] == "foxglove.SceneUpdate"
    assert names[fx.TOPIC_LOG] == "foxglove.Log"
    for s in doc["schemas"]:
        if s["name"].startswith("foxglove."):
            assert s["data"].encode() == fx.foxglove_schema(s["name"]).data


def test_a_recovered_file_reads_in_foxglove_as_in_python(tmp_path: Path) -> None:
    path = write_mission(tmp_path / "syn.mcap", chunk_size=32 * 1024)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    report = recover(cut, tmp_path / "rec.mcap")
    assert 0 < report.messages < open_recording(path).message_count
    streamed = read_js(cut, stream=True)
    assert not streamed["done"]
    assert sum(streamed["messages"].values()) == report.messages
    assert (
        js_view(read_js(tmp_path / "rec.mcap"))["messages"]
        == python_view(tmp_path / "rec.mcap")["messages"]
    )


def test_the_indexed_reader_refuses_a_truncated_file(tmp_path: Path) -> None:
    path = write_mission(tmp_path / "syn.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    assert NODE is not None
    result = subprocess.run(
        [NODE, str(JS / "read_mcap.mjs"), str(cut)], capture_output=True, text=True, timeout=100
    )
    assert result.returncode == 1 and "magic" in result.stderr.lower()
