"""``recover``: a truncated file becomes a valid, indexed one with every complete chunk;
bad input is one line and exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from groundstation.cli import main as cli_main
from groundstation.recording.reading import RecordingReadError, open_recording
from groundstation.recording.recover import recover
from groundstation.recording.writer import McapSink, RecordingError
from shared.messages import RssiSample, encode
from tests.mission_harness import run_module


def full_recording(path: Path, n: int = 4000) -> Path:
    with McapSink(path, chunk_size=8192, flush_interval_s=None, fsync=False) as sink:
        sink.add_metadata("rangecover", {"mission": "m"})
        sink.add_attachment("s.toml", "application/toml", b"[mission]\n", 0)
        for seq in range(n):
            topic = f"rangecover/m/beacon/b{seq % 2}/rssi"
            payload = encode(
                RssiSample(beacon=f"b{seq % 2}", seq=seq, stamp_ns=seq, rssi_dbm=-50.0)
            )
            sink.write(topic, RssiSample, payload, seq, seq)
    return path


def messages(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.sequence, m.log_time, m.publish_time, m.data)
            for _s, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def complete_chunk_messages(path: Path, cut: int) -> int:
    """Messages in the chunks of ``path`` that end before byte ``cut``."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        total = 0
        for index in summary.chunk_indexes:
            if index.chunk_start_offset + index.chunk_length <= cut:
                f.seek(index.chunk_start_offset + 1 + 8)
                chunk = Chunk.read(ReadDataStream(f))
                total += sum(isinstance(r, Message) for r in breakup_chunk(chunk))
    return total


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.61, 0.9, 0.999])
def test_every_complete_chunk_is_recovered(tmp_path: Path, fraction: float) -> None:
    full = full_recording(tmp_path / "full.mcap")
    data = full.read_bytes()
    cut = int(len(data) * fraction)
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(data[:cut])
    with pytest.raises(RecordingReadError, match="truncated"):
        open_recording(truncated)

    out = tmp_path / "out.mcap"
    report = recover(truncated, out)
    assert not report.complete
    expected = complete_chunk_messages(full, cut)
    assert report.messages == expected > 0
    got = messages(out)
    assert got == messages(full)[:expected]  # a prefix: topics, sequences, times, payloads
    rec = open_recording(out)  # finished and indexed
    assert rec.message_count == expected
    assert rec.metadata["rangecover"] == {"mission": "m"}
    assert [a.name for a in rec.attachments] == ["s.toml"]


def test_a_complete_file_is_copied_whole(tmp_path: Path) -> None:
    full = full_recording(tmp_path / "full.mcap", n=500)
    report = recover(full, tmp_path / "copy.mcap")
    assert report.complete
    assert messages(tmp_path / "copy.mcap") == messages(full)
    with pytest.raises(RecordingError, match="must not be the input"):
        recover(full, full)


def test_cli_prints_the_count_and_writes_no_half_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = full_recording(tmp_path / "full.mcap")
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(full.read_bytes()[:-5000])
    assert cli_main(["recover", str(truncated), str(tmp_path / "ok.mcap")]) == 0
    out = capsys.readouterr().out
    assert "recovered" in out and "messages" in out
    assert not list(tmp_path.glob("*.partial"))


def bad_files(tmp_path: Path) -> dict[str, Path]:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    text = tmp_path / "text.mcap"
    text.write_text("hello, this is not MCAP at all\n")
    magic = tmp_path / "magic.mcap"
    magic.write_bytes(b"\x89MCAP0\r\n")
    folder = tmp_path / "folder.mcap"
    folder.mkdir()
    return {
        "empty": empty,
        "not MCAP": text,
        "no complete chunk": magic,
        "directory": folder,
        "no such file": tmp_path / "missing.mcap",
    }


@pytest.mark.parametrize(
    "kind", ["empty", "not MCAP", "no complete chunk", "directory", "no such file"]
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, kind: str) -> None:
    path = bad_files(tmp_path)[kind]
    result = run_module(
        "groundstation", "recover", str(path), str(tmp_path / "o.mcap"), timeout_s=60
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0]
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "o.mcap").exists()
