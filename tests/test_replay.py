"""``replay``: the recorded relative timing (a fake clock, then real Zenoh between OS
processes), liveliness as tokens, foreign topics named, bad input exit 2."""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from groundstation.cli import main as cli_main
from groundstation.recording.replay import Item, Replayer, ReplayError
from groundstation.recording.topics import LivelinessChange
from groundstation.recording.writer import McapSink, RawSchema
from shared import keys
from shared.messages import RssiSample, decode, encode
from shared.session import ZenohOptions, free_loopback_port, loopback_endpoint, open_session
from tests.mission_harness import wait_for

ROOT = Path(__file__).resolve().parent.parent
MS = 1_000_000
pytestmark = pytest.mark.timeout(120)


class FakeClock:
    def __init__(self) -> None:
        self.now = 1_000 * MS
        self.sent: list[tuple[str, int]] = []

    def __call__(self) -> int:
        return self.now


class FakeStop(threading.Event):
    """``wait`` advances the fake clock instead of sleeping."""

    def __init__(self, clock: FakeClock, stop_after: int | None = None) -> None:
        super().__init__()
        self.clock = clock
        self.stop_after = stop_after

    def wait(self, timeout: float | None = None) -> bool:
        if self.stop_after is not None and len(self.clock.sent) >= self.stop_after:
            self.set()
            return True
        self.clock.now += round((timeout or 0.0) * 1e9)
        return False


def items(log_ms: list[int]) -> list[Item]:
    return [Item("rangecover/m/beacon/b1/rssi", b"{}", t * MS) for t in log_ms]


@pytest.mark.parametrize(
    ("rate", "expected_ms"),
    [(1.0, [0, 100, 350, 1350]), (2.0, [0, 50, 175, 675]), (0.0, [0, 0, 0, 0])],
)
def test_messages_go_out_at_the_recorded_gaps_over_the_rate(
    rate: float, expected_ms: list[int]
) -> None:
    clock = FakeClock()
    start = clock.now
    replayer = Replayer(
        lambda topic, _p: clock.sent.append((topic, clock.now)),
        lambda _t, _a: None,
        rate,
        FakeStop(clock),
        clock_ns=clock,
    )
    assert replayer.play(items([5000, 5100, 5350, 6350]))
    assert [(t - start) // MS for _topic, t in clock.sent] == expected_ms
    assert replayer.stats.sent == 4


def test_stop_ends_a_pass_early_and_bad_rates_are_refused() -> None:
    clock = FakeClock()
    replayer = Replayer(
        lambda topic, _p: clock.sent.append((topic, clock.now)),
        lambda _t, _a: None,
        1.0,
        FakeStop(clock, stop_after=2),
        clock_ns=clock,
    )
    assert not replayer.play(items([0, 10, 20, 30]))
    assert len(clock.sent) == 2
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ReplayError, match="--rate"):
            Replayer(lambda *_: None, lambda *_: None, bad, threading.Event())


GAP_MS = 150


def short_recording(path: Path, foreign: bool = False) -> Path:
    with McapSink(path, flush_interval_s=None) as sink:
        sink.add_metadata("rangecover", {"mission": "rp"})
        alive = keys.alive("rp", "beacon", "b1")
        sink.write(alive, LivelinessChange, encode(LivelinessChange("beacon", "b1", True, 0)), 0, 0)
        for seq in range(8):
            t = (seq + 1) * GAP_MS * MS
            payload = encode(RssiSample(beacon="b1", seq=seq, stamp_ns=t, rssi_dbm=-50.0))
            sink.write(keys.beacon_rssi("rp", "b1"), RssiSample, payload, t, t)
        end = 10 * GAP_MS * MS
        sink.write(
            alive, LivelinessChange, encode(LivelinessChange("beacon", "b1", False, end)), end, end
        )
        if foreign:
            sink.write("/other/robot/odom", RawSchema("nav_msgs/Odometry", b"{}"), b"{}", end, end)
        sink.write("/viz/log", RawSchema("foxglove.Log", b"{}"), b"{}", end, end)
    return path


def replay_into_hub(
    path: Path, *args: str
) -> tuple[list[tuple[int, int]], list[tuple[str, bool]], str]:
    """Run ``replay`` as a child connected to a hub session; (seq, receipt ns), tokens, stderr."""
    endpoint = loopback_endpoint(free_loopback_port())
    received: list[tuple[int, int]] = []
    tokens: list[tuple[str, bool]] = []
    with open_session(ZenohOptions(listen=(endpoint,))) as hub:

        def on_rssi(sample: zenoh.Sample) -> None:
            received.append(
                (decode(RssiSample, sample.payload.to_bytes()).seq, time.monotonic_ns())
            )

        def on_alive(sample: zenoh.Sample) -> None:
            tokens.append((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        subs = [
            hub.declare_subscriber(keys.all_beacon_rssi("rp"), on_rssi),
            hub.liveliness().declare_subscriber(keys.all_alive("rp"), on_alive),
        ]
        try:
            result = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "groundstation",
                    "replay",
                    str(path),
                    "--connect",
                    endpoint,
                    *args,
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=60,
            )
            assert result.returncode == 0, result.stderr
            wait_for("the last sample", lambda: len(received) >= 8, 5)
        finally:
            for sub in subs:
                sub.undeclare()
    return received, tokens, result.stderr


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_over_zenoh_keeps_relative_timing(tmp_path: Path, rate: float) -> None:
    path = short_recording(tmp_path / "short.mcap")
    received, tokens, stderr = replay_into_hub(path, "--rate", str(rate), "--delay", "1.0")
    assert [seq for seq, _ in received] == list(range(8))
    expected = GAP_MS * MS / rate
    for (_, a), (_, b) in itertools.pairwise(received):
        assert abs((b - a) - expected) <= 0.1 * expected
    assert tokens == [
        (keys.alive("rp", "beacon", "b1"), True),
        (keys.alive("rp", "beacon", "b1"), False),
    ]
    assert "view topics not republished" in stderr


def test_foreign_topics_are_skipped_and_named(tmp_path: Path) -> None:
    path = short_recording(tmp_path / "foreign.mcap", foreign=True)
    received, _tokens, stderr = replay_into_hub(path, "--rate", "0", "--delay", "1.0")
    assert len(received) == 8
    assert "skipping 1 foreign topic(s): /other/robot/odom" in stderr


def test_topics_select_by_key_expression(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = short_recording(tmp_path / "short.mcap")
    assert cli_main(["replay", str(path), "--topics", "rangecover/rp/nothing/**"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "matches no mission topic" in err[0]
    assert cli_main(["replay", str(path), "--topics", "a//b"]) == 2
    assert "not a key expression" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["empty", "text", "truncated", "rate", "delay"])
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    path = tmp_path / "f.mcap"
    args: list[str] = []
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("not mcap\n")
    else:
        data = short_recording(tmp_path / "ok.mcap").read_bytes()
        path.write_bytes(data[:-30] if kind == "truncated" else data)
        args = {"truncated": [], "rate": ["--rate", "-2"], "delay": ["--delay", "nan"]}[kind]
    assert cli_main(["replay", str(path), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
