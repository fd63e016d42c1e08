"""``python -m beacon`` as a process: line-fed RSSI, several beacons, bad arguments."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from shared import keys
from shared.messages import RssiSample, decode
from tests.mission_harness import Harness, kill_group, run_module, wait_for, write_scenario

pytestmark = pytest.mark.timeout(60)


def test_readings_from_stdin_are_published_per_beacon_and_bad_lines_counted(
    tmp_path: Path,
) -> None:
    h = Harness(tmp_path, "lines")
    try:
        s = write_scenario(tmp_path / "s.toml", name="lines", count=2)
        sub = h.session.declare_subscriber(
            keys.all_beacon_rssi("lines"), zenoh.handlers.FifoChannel(1000)
        )
        truth = h.session.declare_subscriber(
            keys.all_truth_beacons("lines"), zenoh.handlers.FifoChannel(10)
        )
        beacon = h.spawn(
            "beacon",
            *("--scenario", str(s), "--ids", "b01,b02", "--rssi-from", "-"),
            name="beacon",
            stdin=subprocess.PIPE,
        )
        assert beacon.stdin is not None
        h.wait_alive("beacon", ["b01", "b02"])
        got: list[RssiSample] = []

        def heard(beacon_id: str, rssi: float) -> bool:
            while (sample := sub.try_recv()) is not None:
                got.append(decode(RssiSample, sample.payload.to_bytes()))
            return any(g.beacon == beacon_id and g.rssi_dbm == rssi for g in got)

        beacon.stdin.write(b"b01 -61.5\n")
        beacon.stdin.flush()
        wait_for("b01's reading", lambda: heard("b01", -61.5), 10)
        beacon.stdin.write(b"b01 loud\nzz9 -50\nb02 -70.25\n")
        beacon.stdin.flush()
        wait_for("b02's reading", lambda: heard("b02", -70.25), 10)
        beacon.stdin.close()
        assert [g.seq for g in got if g.beacon == "b01"] == [0]
        assert truth.try_recv() is None  # no simulation truth from a real radio
        sub.undeclare()
        truth.undeclare()
        kill_group(beacon)
        text = h.log("beacon")
        assert '"lines_dropped": {"not-a-number": 1, "unknown-id": 1}' in text, text
    finally:
        h.close()


def test_an_unknown_beacon_id_is_refused_naming_the_known_ones(tmp_path: Path) -> None:
    s = write_scenario(tmp_path / "s.toml", name="bad", count=2)
    done = run_module("beacon", "--scenario", str(s), "--ids", "b01,b07", timeout_s=30)
    assert done.returncode == 2
    err = done.stderr
    assert "b07" in err and "known: b01, b02" in err


def collect(sub: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]]) -> list[RssiSample]:
    got = []
    while (sample := sub.try_recv()) is not None:
        got.append(decode(RssiSample, sample.payload.to_bytes()))
    return got


def test_a_file_is_published_line_by_line_at_its_stamps_and_ends_the_beacon(
    tmp_path: Path,
) -> None:
    h = Harness(tmp_path, "file")
    try:
        s = write_scenario(tmp_path / "s.toml", name="file", count=2)
        lines = tmp_path / "scan.txt"
        # b01: ten readings without a stamp (at once); b02: three stamped ones, in order
        text = "".join(f"b01 -{50 + k}\n" for k in range(10))
        text += "b02 -70 2.0\nb02 -71 2.3\nb02 -72 2.6\n"
        lines.write_text(text)
        sub = h.session.declare_subscriber(
            keys.all_beacon_rssi("file"), zenoh.handlers.FifoChannel(1000)
        )
        beacon = h.spawn(
            "beacon", "--scenario", str(s), "--ids", "b01,b02", "--rssi-from", str(lines),
            name="beacon",
        )  # fmt: skip
        assert beacon.wait(30) == 0, h.log("beacon")
        got = collect(sub)
        b01 = [g for g in got if g.beacon == "b01"]
        b02 = [g for g in got if g.beacon == "b02"]
        assert [g.rssi_dbm for g in b01] == [-(50.0 + k) for k in range(10)]
        assert [g.seq for g in b01] == list(range(10))
        assert [(g.rssi_dbm, g.stamp_ns) for g in b02] == [
            (-70.0, 2_000_000_000),
            (-71.0, 2_300_000_000),
            (-72.0, 2_600_000_000),
        ]
        assert '"lines_accepted": 13' in h.log("beacon")
        sub.undeclare()
    finally:
        h.close()


def test_follow_keeps_the_beacon_up_at_the_end_of_the_lines(tmp_path: Path) -> None:
    h = Harness(tmp_path, "follow")
    try:
        s = write_scenario(tmp_path / "s.toml", name="follow", count=2)
        lines = tmp_path / "scan.txt"
        lines.write_text("b01 -50\n")
        sub = h.session.declare_subscriber(
            keys.all_beacon_rssi("follow"), zenoh.handlers.FifoChannel(100)
        )
        beacon = h.spawn(
            "beacon", "--scenario", str(s), "--id", "b01", "--rssi-from", str(lines),
            "--follow", name="beacon",
        )  # fmt: skip
        got: list[RssiSample] = []
        wait_for("the first reading", lambda: got.extend(collect(sub)) or len(got) == 1, 20)
        with open(lines, "a") as more:
            more.write("b01 -51\n")
        wait_for("the appended reading", lambda: got.extend(collect(sub)) or len(got) == 2, 20)
        assert [g.rssi_dbm for g in got] == [-50.0, -51.0]
        assert beacon.poll() is None
        sub.undeclare()
    finally:
        h.close()


BTMON = """\
> HCI Event: LE Meta Event (0x3e) plen 43                 #1 [hci0] 10.250000
      LE Advertising Report (0x02)
        Num reports: 1
        Event type: Connectable undirected - ADV_IND (0x00)
        Address type: Random (0x01)
        Address: 6c:5d:8e:1a:2b:3c (Resolvable)
        Data length: 31
        RSSI: -67 dBm (0xbd)
> HCI Event: LE Meta Event (0x3e) plen 43                 #2 [hci0] 10.750000
      LE Extended Advertising Report (0x0d)
        Num reports: 1
        Entry 0
          Event type: 0x0013
          Address type: Public (0x00)
          Address: 00:1A:7D:DA:71:13 (OUI 00-1A-7D)
          TX power: 127 dBm
          RSSI: -80 dBm (0xb0)
> HCI Event: LE Meta Event (0x3e) plen 43                 #3 [hci0] 11.250000
      LE Advertising Report (0x02)
        Address: 6C:5D:8E:1A:2B:3C (Resolvable)
        RSSI: -61 dBm (0xc3)
"""


def test_scanner_output_becomes_beacon_lines() -> None:
    from beacon.scanners import BluetoothctlParser, LineWriter, convert

    known = {"6C:5D:8E:1A:2B:3C": "b01"}
    writer = LineWriter(known)
    assert list(convert("btmon", BTMON.splitlines(), writer)) == ["b01 -67", "b01 -61"]
    assert writer.skipped == {"00:1A:7D:DA:71:13": 1}
    stamped = LineWriter(known, stamp_offset_s=100.0)
    assert list(convert("btmon", BTMON.splitlines(), stamped)) == [
        "b01 -67 100.000000",
        "b01 -61 101.000000",
    ]
    ctl = BluetoothctlParser()
    assert ctl.feed("[CHG] Device 6C:5D:8E:1A:2B:3C RSSI: -58") is not None
    reading = ctl.feed("[CHG] Device 6C:5D:8E:1A:2B:3C RSSI: 0xffffffbd (-67)")
    assert reading is not None and (reading.address, reading.rssi_dbm) == (
        "6C:5D:8E:1A:2B:3C",
        -67,
    )
    assert ctl.feed("[NEW] Device 6C:5D:8E:1A:2B:3C tag") is None


def test_scanner_pipes_into_a_beacon(tmp_path: Path) -> None:
    h = Harness(tmp_path, "scan")
    try:
        s = write_scenario(tmp_path / "s.toml", name="scan", count=2)
        sub = h.session.declare_subscriber(
            keys.all_beacon_rssi("scan"), zenoh.handlers.FifoChannel(100)
        )
        scanner = subprocess.run(
            [sys.executable, "-m", "beacon.scanners", "btmon", "--beacon",
             "6C:5D:8E:1A:2B:3C=b01"],
            input=BTMON, capture_output=True, text=True, check=True, timeout=30,
        )  # fmt: skip
        assert scanner.stdout == "b01 -67\nb01 -61\n"
        assert "00:1A:7D:DA:71:13" in scanner.stderr
        beacon = h.spawn(
            "beacon", "--scenario", str(s), "--id", "b01", "--rssi-from", "-",
            name="beacon", stdin=subprocess.PIPE,
        )  # fmt: skip
        assert beacon.stdin is not None
        beacon.stdin.write(scanner.stdout.encode())
        beacon.stdin.close()
        assert beacon.wait(30) == 0, h.log("beacon")
        assert [g.rssi_dbm for g in collect(sub)] == [-67.0, -61.0]
        sub.undeclare()
    finally:
        h.close()
