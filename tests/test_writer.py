"""McapSink: nothing lost on a clean stop, at most ``flush_interval_s`` on a crash;
raw (Foxglove) schemas byte for byte; the recording's metadata holds no secret."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.recording.metadata import public_endpoint, recording_metadata, write_header
from groundstation.recording.reading import open_recording
from groundstation.recording.recover import recover
from groundstation.recording.writer import McapSink, RawSchema, RecordingError
from shared.messages import RssiSample, decode, encode
from shared.session import ZenohOptions

ROOT = Path(__file__).resolve().parent.parent
TOPIC = "rangecover/m/beacon/b1/rssi"


def sample(seq: int, stamp: int = 0) -> bytes:
    return encode(RssiSample(beacon="b1", seq=seq, stamp_ns=stamp, rssi_dbm=-60.0))


def read_seqs(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [
            decode(RssiSample, m.data).seq
            for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def test_a_clean_stop_loses_nothing(tmp_path: Path) -> None:
    path = tmp_path / "clean.mcap"
    with McapSink(path, chunk_size=4096) as sink:
        for seq in range(3000):
            sink.write(TOPIC, RssiSample, sample(seq), seq, seq)
    assert read_seqs(path) == list(range(3000))
    assert sink.finished
    sink.finish()  # twice is fine


def snapshot(path: Path) -> Path:
    """What a SIGKILL would leave: the bytes the OS has now."""
    cut = path.with_name("snapshot.mcap")
    cut.write_bytes(path.read_bytes())
    return cut


def test_the_open_chunk_reaches_the_file_within_the_flush_interval(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    sink = McapSink(path, chunk_size=64 << 20, flush_interval_s=0.05, fsync=False)
    try:
        for seq in range(100):
            sink.write(TOPIC, RssiSample, sample(seq), seq, seq)
        # No more writes: only the flusher thread can close the chunk.
        deadline = time.monotonic() + 10.0
        while sink.flushes == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        report = recover(snapshot(path), tmp_path / "recovered.mcap")
        assert report.messages == 100
        assert read_seqs(tmp_path / "recovered.mcap") == list(range(100))
    finally:
        sink.finish()


def test_without_a_flush_interval_the_open_chunk_is_lost_on_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "no-flush.mcap"
    sink = McapSink(path, chunk_size=64 << 20, flush_interval_s=None, fsync=False)
    try:
        for seq in range(100):
            sink.write(TOPIC, RssiSample, sample(seq), seq, seq)
        time.sleep(0.1)
        assert recover(snapshot(path), tmp_path / "recovered.mcap").messages == 0
    finally:
        sink.finish()


CHILD = """
import sys, time
from pathlib import Path
from groundstation.recording.writer import McapSink
from shared.messages import RssiSample, encode
sink = McapSink(Path(sys.argv[1]), flush_interval_s=float(sys.argv[2]))
seq = 0
while True:
    now = time.monotonic_ns()
    payload = encode(RssiSample(beacon="b1", seq=seq, stamp_ns=now, rssi_dbm=-60.0))
    sink.write("rangecover/m/beacon/b1/rssi", RssiSample, payload, now, now)
    seq += 1
    time.sleep(0.0005)
"""


def test_sigkill_loses_at_most_the_flush_interval(tmp_path: Path) -> None:
    """A writer killed mid-stream: every message older than the interval is recovered
    (the stamps are CLOCK_MONOTONIC, shared by both processes)."""
    path = tmp_path / "killed.mcap"
    interval = 0.2
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(interval)], cwd=ROOT, env=_env()
    )
    try:
        deadline = time.monotonic() + 20
        while (not path.exists() or path.stat().st_size < 20_000) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        killed_at = time.monotonic_ns()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
    out = tmp_path / "recovered.mcap"
    report = recover(path, out)
    assert not report.complete
    seqs = read_seqs(out)
    assert seqs == list(range(len(seqs)))  # a prefix, nothing missing inside
    with open(out, "rb") as f:
        newest = max(m.log_time for _s, _c, m in make_reader(f).iter_messages())
    slack_ns = 300_000_000  # scheduling on a busy 2-core machine
    assert killed_at - newest <= interval * 1e9 + slack_ns


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT)
    return env


def test_a_raw_schema_is_written_byte_for_byte(tmp_path: Path) -> None:
    data = b'{"title": "foxglove.Log", "type": "object"}'
    path = tmp_path / "raw.mcap"
    with McapSink(path) as sink:
        sink.write("/viz/log", RawSchema("foxglove.Log", data), b"{}", 1, 1)
        sink.write("/viz/log", RawSchema("foxglove.Log", data), b"{}", 2, 2)
    rec = open_recording(path)
    (schema,) = rec.schemas.values()
    assert (schema.name, schema.encoding, schema.data) == ("foxglove.Log", "jsonschema", data)


def test_misuse_is_a_recording_error(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="flush interval"):
        McapSink(tmp_path / "x.mcap", flush_interval_s=-1.0)
    sink = McapSink(tmp_path / "y.mcap")
    sink.finish()
    with pytest.raises(RecordingError, match="already finished"):
        sink.write(TOPIC, RssiSample, sample(0), 0, 0)
    with pytest.raises(RecordingError, match="already finished"):
        sink.add_metadata("late", {})
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RecordingError, match="cannot be opened"):
        McapSink(blocker / "z.mcap")


def test_metadata_names_the_setup_and_never_a_secret(tmp_path: Path) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text("[mission]\nname = 'm'\n")
    options = ZenohOptions(
        mode="client",
        connect=("tls/10.0.0.1:7447#root_ca_certificate=/keys/ca.pem",),
        listen=("tcp/127.0.0.1:0",),
        extra={"transport/auth/usrpwd/password": "hunter2"},
    )
    data = recording_metadata("m", scenario, options, epoch_ns=5, scenario_bytes=b"x")
    assert data["mission"] == "m"
    assert data["scenario_name"] == "s.toml"
    assert data["software_version"]
    assert data["zenoh_mode"] == "client"
    assert data["zenoh_connect"] == "tls/10.0.0.1:7447"
    assert data["zenoh_listen"] == "tcp/127.0.0.1:0"
    assert data["epoch_ns"] == "5"
    everything = " ".join(data.values())
    assert "hunter2" not in everything
    assert "ca.pem" not in everything
    assert public_endpoint("tcp/h:1?x=y") == "tcp/h:1"

    path = tmp_path / "h.mcap"
    with McapSink(path) as sink:
        write_header(sink, "m", scenario, options)
    rec = open_recording(path)
    assert rec.metadata["rangecover"]["scenario_sha256"]
    assert [(a.name, a.data) for a in rec.attachments] == [("s.toml", scenario.read_bytes())]
