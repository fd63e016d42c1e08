"""``groundstation command`` and ``groundstation status`` as real processes against a real
mission (drone and beacon processes on loopback Zenoh, started by the test's hub)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from groundstation.status import StatusBoard
from shared.messages import BeaconEstimate, DroneEstimate, DroneState, RssiSample, encode
from tests.mission_harness import ROOT, Harness, run_module, write_scenario

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def mission(tmp_path: Path) -> Iterator[tuple[Harness, Path]]:
    h = Harness(tmp_path, "op", time_scale=5.0)
    try:
        s = write_scenario(tmp_path / "op.toml", name="op", count=3, duration=600.0)
        h.spawn("drone", "--scenario", str(s), name="drone")
        h.spawn("beacon", "--scenario", str(s), "--ids", "b01,b02,b03", name="beacons")
        h.wait_alive("drone", ["d1"])
        h.wait_alive("beacon", ["b01", "b02", "b03"])
        yield h, s
    finally:
        h.close()


def command(h: Harness, scenario: Path, name: str) -> subprocess.CompletedProcess[str]:
    return run_module(
        "groundstation", "command", name, "--scenario", str(scenario), "--connect", h.endpoint
    )


def status_once(h: Harness, *extra: str) -> dict[str, object]:
    done = run_module(
        "groundstation", "status", "--mission", "op", "--once", "--json",
        "--connect", h.endpoint, *extra,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    snap: dict[str, object] = json.loads(done.stdout)
    return snap


def test_command_flies_the_mission_and_status_shows_it(mission: tuple[Harness, Path]) -> None:
    h, s = mission
    idle = status_once(h)
    assert idle["mode"] == "IDLE"
    refused = command(h, s, "hold")
    assert (refused.returncode, refused.stdout.strip()) == (1, "IDLE")
    assert "cannot hold in mode IDLE" in refused.stderr

    started = command(h, s, "start")
    assert (started.returncode, started.stdout.strip()) == (0, "NAVIGATING"), started.stderr
    h.wait_state("the drone navigating", lambda st: st.mode == "NAVIGATING")
    held = command(h, s, "hold")
    assert (held.returncode, held.stdout.strip()) == (0, "HOLDING")
    snap = status_once(h)
    assert snap["mode"] == "HOLDING"
    beacons = snap["beacons"]
    assert isinstance(beacons, dict) and sorted(beacons) == ["b01", "b02", "b03"]
    for b in beacons.values():
        assert b["alive"] is True
        assert b["samples"] > 0 and 0 <= b["rssi_age_s"] < 1.0
    assert isinstance(snap["position"], list) and len(snap["position"]) == 3

    # back to the mode it held from: NAVIGATING, or a later one if the mission reached
    # its goal before the hold (the commands are processes of their own)
    resumed = command(h, s, "resume")
    assert resumed.returncode == 0
    assert resumed.stdout.strip() in ("NAVIGATING", "ASCENDING", "HOVERING", "CRUISING")
    assert command(h, s, "land").stdout.strip() == "LANDING"
    after_land = command(h, s, "resume")
    assert after_land.returncode == 1 and after_land.stdout.strip() in ("LANDING", "LANDED")


def test_status_live_view_renders_until_interrupted(mission: tuple[Harness, Path]) -> None:
    h, s = mission
    view = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "status", "--scenario", str(s),
         "--connect", h.endpoint, "--rate", "4"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        h.wait_state("a few states", lambda st: st.seq > 30)
        assert command(h, s, "start").returncode == 0
        navigating = h.wait_state("the drone navigating", lambda st: st.mode == "NAVIGATING")
        # several of the view's refreshes after it (its last frame is what it prints)
        h.wait_state("a few more states", lambda st: st.seq > navigating.seq + 50)
    finally:
        view.send_signal(signal.SIGINT)
        out, err = view.communicate(timeout=20)
    assert view.returncode == 0, err
    assert "mission op" in out and "NAVIGATING" in out
    for b in ("b01", "b02", "b03"):
        assert b in out


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    no_target = run_module("groundstation", "command", "start")
    assert no_target.returncode == 2 and "--mission" in no_target.stderr
    bad_name = run_module("groundstation", "command", "start", "--mission", "a/b")
    assert bad_name.returncode == 2 and len(bad_name.stderr.strip().splitlines()) == 1
    unknown = run_module("groundstation", "command", "fly", "--mission", "m")
    assert unknown.returncode == 2 and "invalid choice" in unknown.stderr
    nobody = run_module(
        "groundstation", "command", "start", "--mission", "nobody", "--timeout", "0.5"
    )
    assert nobody.returncode == 1 and "not heard" in nobody.stderr


def state(mode: str, x: float = 0.0, y: float = 0.0) -> bytes:
    return encode(
        DroneState(
            drone="d1", seq=1, stamp_ns=2_000_000_000, position=(x, y, 5.0),
            heading_rad=0.0, speed_mps=0.5, mode=mode, dropped={"rssi/decode": 2},
        )
    )  # fmt: skip


def test_status_board_ratio_ages_and_bad_payloads() -> None:
    board = StatusBoard("m", "d1")
    board.on_state(state("NAVIGATING", x=1.0, y=0.0), now=10.0)
    estimate = DroneEstimate(
        drone="d1",
        seq=1,
        stamp_ns=2_000_000_000,
        beacons=(
            BeaconEstimate(beacon="b01", range_m=1.0, range_rate_mps=0.0, position=(-1.0, 0.0)),
            BeaconEstimate(beacon="b02", range_m=1.0, range_rate_mps=0.0, position=(1.0, 0.0)),
        ),
    )
    board.on_estimate(encode(estimate), now=10.0)
    sample = RssiSample(beacon="b01", seq=0, stamp_ns=1, rssi_dbm=-55.0)
    board.on_rssi("b01", encode(sample), now=10.5)
    board.on_alive("beacon", "b01", True)
    board.on_alive("beacon", "b02", False)
    board.on_rssi("b02", b"{oops", now=10.6)
    snap = board.snapshot(now=11.0)
    # Drone at (1, 0); estimates at (-1, 0) and (1, 0): circle r = 1, farthest 2 m away.
    assert snap["ratio"] == pytest.approx(2.0)
    assert snap["estimate"] == {"center": [0.0, 0.0], "radius_m": 1.0}
    beacons = snap["beacons"]
    assert beacons["b01"]["rssi_age_s"] == pytest.approx(0.5)
    assert beacons["b01"]["alive"] is True and beacons["b02"]["alive"] is False
    assert beacons["b02"]["rssi_age_s"] is None
    assert snap["bad_payloads"] == 1 and snap["dropped"] == {"rssi/decode": 2}


def test_a_recording_or_binary_as_scenario_and_a_bad_key_expression_are_one_line(
    tmp_path: Path,
) -> None:
    binary = tmp_path / "photo.jpg"
    binary.write_bytes(b"\xff\xd8\xff\xe0" + bytes(range(256)))
    for argv in (
        ["groundstation", "simulate", str(binary)],
        ["beacon", "--scenario", str(binary), "--all"],
        ["drone", "--scenario", str(binary)],
        ["groundstation", "command", "start", "--scenario", str(binary)],
    ):
        done = run_module(*argv)
        assert done.returncode == 2, argv
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "not a text (UTF-8) file" in lines[0], done.stderr
    recording = tmp_path / "empty.mcap"
    from groundstation.recording.writer import McapSink

    with McapSink(recording, flush_interval_s=None):
        pass
    bad_key = run_module("groundstation", "replay", str(recording), "--topics", "a//b")
    lines = bad_key.stderr.strip().splitlines()
    assert bad_key.returncode == 2 and len(lines) == 1, bad_key.stderr
    assert "empty chunks" in lines[0] and ".rs:" not in lines[0] and "cargo" not in lines[0]
    bad_mode = run_module("drone", "--scenario", str(ROOT / "scenarios/fig5.toml"),
                          "--zenoh-set", 'mode="bogus"')  # fmt: skip
    lines = bad_mode.stderr.strip().splitlines()
    assert bad_mode.returncode == 2 and len(lines) == 1 and ".rs:" not in lines[0], lines


HELP_PAGES = [
    ["groundstation"],
    *[["groundstation", c] for c in ("simulate", "run", "command", "status", "record",
                                     "replay", "analyze", "recover", "experiment", "certs")],
    ["beacon"],
    ["beacon.scanners"],
    ["drone"],
    ["drone.relay"],
]  # fmt: skip


def test_help_pages_are_plain_words() -> None:
    from drone.cli import build_parser as drone_parser
    from groundstation.cli import build_parser as gs_parser

    parsers = {"groundstation": gs_parser(), "drone": drone_parser()}
    for argv in HELP_PAGES:
        if argv[0] in parsers:
            parser = parsers[argv[0]]
            text = parser.format_help() if len(argv) == 1 else _sub_help(parser, argv[1])
        else:
            done = run_module(*argv, "--help")
            assert done.returncode == 0, done.stderr
            text = done.stdout
        for markup in ("``", ":func:", ":class:", ":mod:", ":meth:", "argparse", ".md"):
            assert markup not in text, f"{' '.join(argv)} --help shows {markup!r}"


def _sub_help(parser: object, name: str) -> str:
    import argparse

    assert isinstance(parser, argparse.ArgumentParser)
    for action in parser._subparsers._group_actions:  # type: ignore[union-attr]
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name].format_help()
    raise AssertionError(name)
