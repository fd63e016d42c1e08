"""The recorder's Zenoh side, over two real sessions on loopback, read back with the
official MCAP reader."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import pytest
import zenoh
from mcap.reader import make_reader

from groundstation.recording.recorder import Recorder
from groundstation.recording.topics import LivelinessChange, message_type_of_key
from groundstation.recording.writer import McapSink
from shared import keys
from shared.cached import CachedPublisher
from shared.clock import MissionClock
from shared.messages import DroneEstimate, DroneState, RssiSample, Truth, decode, encode
from shared.session import ZenohOptions, free_loopback_port, loopback_endpoint, open_session
from tests.mission_harness import ROOT, kill_group, wait_for

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize(
    ("key", "expected"),
    [
        (keys.beacon_rssi("m", "b1"), RssiSample),
        (keys.drone_state("m", "d1"), DroneState),
        (keys.drone_estimate("m", "d1"), DroneEstimate),
        (keys.truth_beacon("m", "b1"), Truth),
        (keys.truth_drone("m", "d1"), Truth),
        (keys.drone_cmd("m", "d1"), None),
        ("rangecover/m/beacon/b1/other", None),
        ("rangecover/other/beacon/b1/rssi", None),
    ],
)
def test_each_key_has_one_message_type(key: str, expected: type | None) -> None:
    assert message_type_of_key("m", key) is expected


def test_the_recorder_writes_every_valid_sample_with_its_stamp(tmp_path: Path) -> None:
    endpoint = loopback_endpoint(free_loopback_port())
    clock = MissionClock(time.time_ns())
    out = tmp_path / "r.mcap"
    key = keys.beacon_rssi("m", "b1")
    with (
        open_session(ZenohOptions(listen=(endpoint,))) as pub_session,
        open_session(ZenohOptions(connect=(endpoint,))) as rec_session,
    ):
        watch = pub_session.liveliness().declare_subscriber(
            keys.all_alive("m"), zenoh.handlers.FifoChannel(64), history=True
        )
        with McapSink(out) as sink, Recorder(rec_session, "m", sink, clock) as recorder:
            wait_for("the recorder's token", watch.try_recv, 10)
            token = pub_session.liveliness().declare_token(keys.alive("m", "beacon", "b1"))
            publisher = pub_session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
            for seq in range(500):
                sample = RssiSample(beacon="b1", seq=seq, stamp_ns=1000 + seq, rssi_dbm=-60.0)
                publisher.put(encode(sample))
            publisher.put(b"not json")
            pub_session.put("rangecover/m/unknown/thing", b"{}")
            pub_session.put("rangecover/other/beacon/b1/rssi", b"{}")  # another mission
            wait_for("500 samples", lambda: sink.messages >= 502, 10)  # + 2 tokens
            token.undeclare()
            wait_for("the token's end", lambda: sink.messages >= 503, 10)
        watch.undeclare()
        publisher.undeclare()
    assert recorder.dropped == {"decode": 1, "unknown-key": 1}
    assert sink.finished

    with open(out, "rb") as stream:
        reader = make_reader(stream)
        rows = [(s.name if s else "", c.topic, m) for s, c, m in reader.iter_messages()]
    rssi = [m for name, topic, m in rows if topic == key]
    assert all(name == "RssiSample" for name, topic, _ in rows if topic == key)
    assert [decode(RssiSample, m.data).seq for m in rssi] == list(range(500))
    # publish time: the wall-clock instant of the stamp; log time: the wall clock on receipt
    assert [m.publish_time for m in rssi] == [clock.wall_ns_at(1000 + i) for i in range(500)]
    assert all(clock.epoch_ns < m.log_time <= time.time_ns() for m in rssi)
    changes = [
        decode(LivelinessChange, m.data)
        for name, topic, m in rows
        if topic == keys.alive("m", "beacon", "b1")
    ]
    assert [c.alive for c in changes] == [True, False]
    assert all(c.role == "beacon" and c.id == "b1" for c in changes)


def test_a_recorder_started_late_records_what_the_caches_hold(tmp_path: Path) -> None:
    """A recorder started again on a new file (after a crash) records what the cached
    publishers published before it, also of a publisher that goes on publishing (whose
    live samples, without a history query, would show the new subscriber no gap)."""
    endpoint = loopback_endpoint(free_loopback_port())
    clock = MissionClock(time.time_ns())
    out = tmp_path / "late.mcap"
    rssi_key, state_key = keys.beacon_rssi("m", "b1"), keys.drone_state("m", "d1")
    state = DroneState(
        drone="d1", seq=0, stamp_ns=0, position=(0.0, 0.0, 1.0), heading_rad=0.0,
        speed_mps=0.0, mode="IDLE",
    )  # fmt: skip
    with open_session(ZenohOptions(listen=(endpoint,))) as pub_session:
        rssi = CachedPublisher(pub_session, rssi_key, depth=1000, budget_bytes=1 << 20,
                               express=False)  # fmt: skip
        states = CachedPublisher(pub_session, state_key, depth=1000, budget_bytes=1 << 20,
                                 express=True)  # fmt: skip

        def put(seq: int) -> None:
            sample = RssiSample(beacon="b1", seq=seq, stamp_ns=seq, rssi_dbm=-60.0)
            rssi.put(encode(sample), timestamp=pub_session.new_timestamp())
            states.put(encode(msgspec.structs.replace(state, seq=seq)))

        try:
            for seq in range(50):
                put(seq)
            # A recorder started again is a new process with a session of its own, opened
            # after the publishers were declared.
            with (
                open_session(ZenohOptions(connect=(endpoint,))) as rec_session,
                McapSink(out) as sink,
                Recorder(rec_session, "m", sink, clock),
            ):
                for seq in range(50, 100):  # live, every 10 ms
                    put(seq)
                    time.sleep(0.01)
                wait_for("200 samples", lambda: sink.messages >= 200, 10)
                time.sleep(0.5)
        finally:
            rssi.undeclare()
            states.undeclare()
    with open(out, "rb") as stream:
        rows = [(c.topic, m.data) for _, c, m in make_reader(stream).iter_messages()]
    got_rssi = [decode(RssiSample, d).seq for t, d in rows if t == rssi_key]
    got_states = [decode(DroneState, d).seq for t, d in rows if t == state_key]
    assert sorted(got_rssi) == list(range(100)), f"{100 - len(set(got_rssi))} RSSI missing"
    assert sorted(got_states) == list(range(100)), f"{100 - len(set(got_states))} missing"


def test_a_recorder_started_while_its_router_is_unreachable_waits_and_records(
    tmp_path: Path,
) -> None:
    """A client recorder restarted during a backhaul cut: none of its routers answers, so
    it tries again (it neither exits nor writes a file meanwhile), and records once one
    does."""
    endpoint = loopback_endpoint(free_loopback_port())
    out = tmp_path / "r.mcap"
    log = open(tmp_path / "recorder.log", "wb")  # noqa: SIM115
    process = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "record", "--mission", "m", "--out", str(out),
         "--mode", "client", "--connect", endpoint],
        cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    log.close()
    try:
        time.sleep(2.0)
        assert process.poll() is None, (tmp_path / "recorder.log").read_text()
        assert not out.exists()
        key = keys.beacon_rssi("m", "b1")
        with open_session(ZenohOptions(mode="router", listen=(endpoint,))) as router:
            watch = router.liveliness().declare_subscriber(
                keys.all_alive("m"), zenoh.handlers.FifoChannel(64), history=True
            )
            wait_for("the recorder's token", watch.try_recv, 15)
            for seq in range(20):
                router.put(
                    key, encode(RssiSample(beacon="b1", seq=seq, stamp_ns=seq, rssi_dbm=-60.0))
                )
            time.sleep(1.0)
            process.send_signal(signal.SIGINT)
            assert process.wait(15) == 0, (tmp_path / "recorder.log").read_text()
            watch.undeclare()
    finally:
        kill_group(process)
    assert "trying again" in (tmp_path / "recorder.log").read_text()
    with open(out, "rb") as stream:
        rows = [(c.topic, m.data) for _, c, m in make_reader(stream).iter_messages()]
    assert sorted(decode(RssiSample, d).seq for t, d in rows if t == key) == list(range(20))


def test_a_recorder_linked_but_not_fed_while_a_drone_lives_opens_its_session_anew(
    tmp_path: Path,
) -> None:
    """A drone's token alive and no sample for ``--reopen-after`` s, the router still
    listed: the recorder's session counts as silent, is opened anew, and records on into
    the same file. With no drone alive, the same quiet is not a silence."""
    endpoint = loopback_endpoint(free_loopback_port())
    out = tmp_path / "r.mcap"
    log_path = tmp_path / "recorder.log"
    log = open(log_path, "wb")  # noqa: SIM115
    process = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "record", "--mission", "m", "--out", str(out),
         "--mode", "client", "--connect", endpoint, "--reopen-after", "1"],
        cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    log.close()
    key = keys.beacon_rssi("m", "b1")
    try:
        with open_session(ZenohOptions(mode="router", listen=(endpoint,))) as router:
            watch = router.liveliness().declare_subscriber(
                keys.all_alive("m"), zenoh.handlers.FifoChannel(64), history=True
            )
            wait_for("the recorder's token", watch.try_recv, 15)
            time.sleep(3.0)  # quiet, no drone: not a silence
            assert "opened anew" not in log_path.read_text()
            token = router.liveliness().declare_token(keys.alive("m", "drone", "d1"))
            wait_for("a reopen", lambda: "without a sample" in log_path.read_text(), 15)

            def declared_again() -> bool:
                sample = watch.try_recv()
                return sample is not None and sample.kind == zenoh.SampleKind.PUT

            wait_for("the new session's token", declared_again, 15)
            for seq in range(20):
                router.put(
                    key, encode(RssiSample(beacon="b1", seq=seq, stamp_ns=seq, rssi_dbm=-60.0))
                )
            time.sleep(1.0)
            token.undeclare()
            process.send_signal(signal.SIGINT)
            assert process.wait(15) == 0, log_path.read_text()
            watch.undeclare()
    finally:
        kill_group(process)
    with open(out, "rb") as stream:
        rows = [(c.topic, m.data) for _, c, m in make_reader(stream).iter_messages()]
    assert sorted(decode(RssiSample, d).seq for t, d in rows if t == key) == list(range(20))
