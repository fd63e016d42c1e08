"""``run --live PORT``: a real client of the Foxglove WebSocket protocol subscribes while a
mission flies and receives SceneUpdate and pose messages (and the raw topics); the MCAP
log times are wall-clock nanoseconds."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.recording import foxglove as fox
from shared import keys
from shared.session import free_loopback_port
from tests.foxglove_client import collect, connect_when_up
from tests.mission_harness import ROOT, kill_group, write_scenario

pytestmark = pytest.mark.timeout(180)


def test_run_live_serves_the_views_and_raw_topics_while_the_mission_flies(
    tmp_path: Path,
) -> None:
    scenario = write_scenario(tmp_path / "live.toml", name="live", count=4, duration=60.0)
    port = free_loopback_port()
    before_ns = time.time_ns()
    run = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "run", str(scenario), "--time-scale", "2",
         "--out", str(tmp_path / "logs"), "--live", str(port), "--json", "--no-report"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        url = f"ws://127.0.0.1:{port}"
        connect_when_up(url)
        state_topic = keys.drone_state("live", "d1")
        got = collect(
            url,
            {fox.SCENE_UPDATE, fox.POSE_IN_FRAME, state_topic},
            {fox.SCENE_UPDATE: 3, fox.POSE_IN_FRAME: 20, "DroneState": 20},
        )
        out, err = run.communicate(timeout=120)
    finally:
        kill_group(run)  # type: ignore[arg-type]  # text-mode Popen
    assert run.returncode == 0, err
    assert got.server_info.get("name") == "rangecover"
    assert got.count(fox.SCENE_UPDATE) >= 3 and got.count(fox.POSE_IN_FRAME) >= 20
    states = [m.payload for m in got.messages if m.schema_name == "DroneState"]
    seen = {(c["topic"], c["schemaName"]) for c in got.channels.values()}
    assert len(states) >= 20, (
        f"{len(got.messages)} messages; channels {sorted(seen)}; subscribed {got.subscribed};"
        f" other ops {got.other_ops[:5]}"
    )
    assert len(states) >= 20 and {s["mode"] for s in states} & {"NAVIGATING", "HOVERING"}
    topics = {c["topic"] for c in got.channels.values()}
    assert {fox.TOPIC_POSE, fox.TOPIC_CIRCLES, state_topic} <= topics
    pose = next(m for m in got.messages if m.schema_name == fox.POSE_IN_FRAME)
    assert pose.topic == fox.TOPIC_POSE and pose.payload["frame_id"] == fox.MAP_FRAME
    assert before_ns < pose.log_time < time.time_ns()  # wall clock
    result = json.loads(out)
    assert result["converged"] is True

    # The file: log times on the wall clock, mission time in the messages and metadata.
    (mcap,) = (tmp_path / "logs").glob("*.mcap")
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}["rangecover"]
        epoch, scale = int(meta["epoch_ns"]), float(meta["time_scale"])
        checked = 0
        for _s, _channel, message in reader.iter_messages(topics=[state_topic]):
            stamp = json.loads(message.data)["stamp_ns"]
            assert before_ns < message.log_time < time.time_ns()
            assert message.publish_time == epoch + round(stamp / scale)
            assert 0 <= message.log_time - message.publish_time < 1_000_000_000
            checked += 1
        assert checked > 20
