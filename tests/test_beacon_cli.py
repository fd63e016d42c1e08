"""``python -m beacon`` as a process: line-fed RSSI, several beacons, bad arguments."""

from __future__ import annotations

import subprocess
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
