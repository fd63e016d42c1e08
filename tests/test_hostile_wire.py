"""A stranger on the mission's port, with a Zenoh session of its own and none of the
project's code but the key names: a 2 000-deep JSON document on every key every process
reads (RSSI, truth, state, estimate, logs) and as a ``cmd`` query, well-formed RSSI of
made-up beacons that hold no liveliness token, and a well-formed drone pose stamped an
hour ahead. The launcher, the recorder, the beacons and the drone all live on, no
stranger joins the group, the mission reaches its goal, the launcher's exit code agrees
with its result, and the drone still answers commands."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import msgspec
import pytest
import zenoh
from mcap.reader import make_reader

from shared import keys
from shared.clock import NS_PER_S
from shared.messages import Command, CommandReply, DroneState, RssiSample, Truth, decode, encode
from shared.session import ZenohOptions, open_session
from tests.mission_harness import ROOT, children_of, kill_group, wait_for, write_scenario

pytestmark = pytest.mark.timeout(150)

DEPTH = 2000
DEEP = b'{"a":' * DEPTH + b"1" + b"}" * DEPTH
DEEP_ARRAYS = b'{"beacon":"b01","seq":1,"stamp_ns":1,"rssi_dbm":-50,"x":' + b"[" * DEPTH
DEEP_ARRAYS += b"]" * DEPTH + b"}"
BEACONS = ("b01", "b02", "b03", "b04")
STRANGERS_PER_ROUND = 20
AHEAD_NS = 3600 * 10**9
"""A well-formed drone pose stamped an hour into the mission."""


def hostile_keys(mission: str) -> list[str]:
    drone = "d1"
    found = [keys.drone_state(mission, drone), keys.drone_estimate(mission, drone)]
    found.append(keys.truth_drone(mission, drone))
    for b in BEACONS:
        found += [keys.beacon_rssi(mission, b), keys.truth_beacon(mission, b)]
        found.append(keys.log(mission, "beacon", b))
    found += [keys.log(mission, "drone", drone), keys.log(mission, "recorder", "recorder")]
    return found


def hub_endpoint(launcher_pid: int) -> str:
    """The ``--connect`` endpoint the launcher gave its children."""

    def found() -> str | None:
        for pid in children_of(launcher_pid):
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
            if "--connect" in argv:
                return argv[argv.index("--connect") + 1]
        return None

    endpoint: str = wait_for("the launcher's children", found, timeout_s=30)
    return endpoint


def ask(session: zenoh.Session, key: str, payload: bytes) -> list[CommandReply]:
    replies = []
    for reply in session.get(key, payload=payload, timeout=5.0):
        sample = reply.ok if reply.ok is not None else reply.err
        assert sample is not None
        replies.append(decode(CommandReply, sample.payload.to_bytes()))
    return replies


def test_deep_json_on_every_key_kills_nothing_and_the_mission_reaches_its_goal(
    tmp_path: Path,
) -> None:
    mission = "hostile"
    scenario = write_scenario(tmp_path / "s.toml", name=mission, count=4, duration=60.0)
    out = tmp_path / "logs"
    argv = [sys.executable, "-m", "groundstation", "run", str(scenario), "--json"]
    argv += ["--time-scale", "2", "--out", str(out), "--no-report"]
    launcher = subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    done = threading.Event()
    puts = 0
    try:
        endpoint = hub_endpoint(launcher.pid)
        with open_session(ZenohOptions(connect=(endpoint,))) as session:
            targets = hostile_keys(mission)

            def flood() -> None:
                nonlocal puts
                seq = 0
                while not done.wait(0.05):
                    for key in targets:
                        session.put(key, DEEP)
                        session.put(key, DEEP_ARRAYS)
                        puts += 2
                    ahead = Truth(id="d1", stamp_ns=AHEAD_NS, position=(99.0, 99.0, 1.0))
                    session.put(keys.truth_drone(mission, "d1"), encode(ahead))
                    puts += 1
                    for n in range(STRANGERS_PER_ROUND):
                        ident = f"x{(seq * STRANGERS_PER_ROUND + n) % 10_000:05d}"
                        stranger = RssiSample(beacon=ident, seq=seq, stamp_ns=1, rssi_dbm=-40.0)
                        session.put(keys.beacon_rssi(mission, ident), encode(stranger))
                    seq += 1

            flooder = threading.Thread(target=flood, name="flood")
            flooder.start()
            try:
                cmd = keys.drone_cmd(mission, "d1")
                wait_for("the drone's cmd queryable", lambda: ask(session, cmd, DEEP), 30, 0.2)
                for _ in range(20):
                    for payload in (DEEP, DEEP_ARRAYS):
                        (reply,) = ask(session, cmd, payload)
                        assert not reply.ok and "nested deeper" in (reply.error or "")
                hold = encode(Command(command="hold"))
                held = wait_for("hold taken", lambda: ask(session, cmd, hold)[0].ok, 30, 0.1)
                (resumed,) = ask(session, cmd, encode(Command(command="resume")))
                assert held and resumed.ok, resumed
                stdout, stderr = launcher.communicate(timeout=120)
            finally:
                done.set()
                flooder.join()
    finally:
        kill_group(launcher)  # type: ignore[arg-type]
    # The flood lasts the mission: at time scale 2, 5 565-5 670 puts in 3 runs (at 4, 920-1 100).
    assert puts > 1000
    result = json.loads(stdout.decode().strip().splitlines()[-1])
    assert launcher.returncode == 0, stderr.decode()[-3000:]
    assert result["converged"] is True
    (log_dir,) = out.glob("*.logs")
    recorder_log = (log_dir / "recorder.log").read_text()
    assert "died" not in recorder_log
    summary = json.loads(recorder_log.split("recorder: finished ")[1].split(": ", 1)[1])
    assert summary["dropped"]["decode"] > 1000
    assert summary["dropped"]["future"] > 0  # the pose stamped an hour ahead
    drone_log = (log_dir / "drone.log").read_text()
    stats = json.loads(drone_log.split("drone: stats ")[1].splitlines()[0])
    # every beacon was a member (by the end some may have stopped before the drone)
    assert stats["beacons_admitted"] == len(BEACONS)
    assert stats["dropped"]["rssi/not_member"] > 1000
    assert stats["dropped"]["rssi/decode"] > 100
    # The beacons read at the drone's true poses, not at the one stamped an hour ahead,
    # and the recording holds none of it.
    mcap = next(out.glob("*.mcap"))
    with open(mcap, "rb") as f:
        stamps = [
            decode(Truth, m.data).stamp_ns
            for _, _, m in make_reader(f).iter_messages(topics=[keys.truth_drone(mission, "d1")])
        ]
    assert stamps and max(stamps) < AHEAD_NS
    beacon_stats = [
        json.loads(log.read_text().split("beacon: stats ")[1].splitlines()[0])
        for log in log_dir.glob("beacon*.log")
    ]
    assert beacon_stats and all(b["dropped_pose"] > 0 for b in beacon_stats), beacon_stats


@pytest.mark.parametrize("ahead_s", [-0.5, 1.5])
def test_a_strangers_goal_state_on_the_drones_key_is_no_success(
    tmp_path: Path, ahead_s: float
) -> None:
    """A stranger puts a well-formed state on the drone's own key: HOVERING, goal
    reached, stamped ``ahead_s`` from the drone's newest state. On the open profile
    nothing tells its session from the drone's, but the drone's own states contradict it
    (span.OneWriter): the mission fails, saying so, and the result is not converged."""
    mission = "forged"
    scenario = write_scenario(tmp_path / "s.toml", name=mission, count=4, duration=60.0)
    argv = [sys.executable, "-m", "groundstation", "run", str(scenario), "--json"]
    argv += ["--time-scale", "4", "--out", str(tmp_path / "logs"), "--no-report"]
    launcher = subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    key = keys.drone_state(mission, "d1")
    try:
        with open_session(ZenohOptions(connect=(hub_endpoint(launcher.pid),))) as session:
            heard = session.declare_subscriber(key, zenoh.handlers.RingChannel(1))

            def newest() -> DroneState | None:
                sample = heard.try_recv()
                state = None if sample is None else decode(DroneState, sample.payload.to_bytes())
                navigating = state is not None and state.mode == "NAVIGATING"
                return state if navigating and state.stamp_ns >= 2 * NS_PER_S else None

            real = wait_for("the drone navigating 2 s in", newest, timeout_s=60)
            forged = msgspec.structs.replace(
                real,
                seq=real.seq + 1,
                stamp_ns=real.stamp_ns + round(ahead_s * 1e9),
                mode="HOVERING",
                goal_reached=True,
            )
            session.put(key, encode(forged))
            stdout, stderr = launcher.communicate(timeout=120)
    finally:
        kill_group(launcher)  # type: ignore[arg-type]
    assert launcher.returncode == 1, stderr.decode()[-2000:]
    result = json.loads(stdout.decode().strip().splitlines()[-1])
    assert result["converged"] is False
    assert f"the states on {key} are not all the drone's" in stderr.decode()
