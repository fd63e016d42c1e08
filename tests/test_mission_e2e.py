"""Whole missions through the launcher: real processes, real Zenoh, real MCAP files."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from drone.strategies import STRATEGIES
from groundstation.launcher import LaunchArgumentError, LaunchTimings, run_mission
from groundstation.recording import foxglove as fox
from groundstation.simulate import simulate
from shared import keys
from shared.clock import NS_PER_S, MissionClock
from shared.messages import DroneState, RssiSample, Truth, decode
from shared.radio import RadioModel
from shared.result import parse_result
from shared.scenario import load_scenario
from tests.mission_harness import ROOT, children_of, kill_group, wait_for, write_scenario

pytestmark = pytest.mark.timeout(180)

FAST = 10.0
"""Time scale of these runs: mission time runs 10× wall time."""


def read_mcap(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, int, bytes]]]]:
    """(topic -> schema name, topic -> [(log_time, publish_time, data)]) with the
    official reader."""
    schemas: dict[str, str] = {}
    messages: dict[str, list[tuple[int, int, bytes]]] = defaultdict(list)
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema"
            json.loads(schema.data)
        for channel in summary.channels.values():
            assert channel.message_encoding == "json"
        for used, channel, message in reader.iter_messages():
            assert used is not None
            schemas[channel.topic] = used.name
            messages[channel.topic].append((message.log_time, message.publish_time, message.data))
    return schemas, messages


def published_counts(log_dir: Path) -> dict[str, int]:
    """Samples each beacon was said to publish (the stats line of its process's log)."""
    counts: dict[str, int] = {}
    for log in log_dir.glob("beacon*.log"):
        match = re.search(r"beacon: stats (\{.*\})", log.read_text())
        assert match, f"{log} has no stats line:\n{log.read_text()}"
        counts.update(json.loads(match.group(1))["per_beacon"])
    return counts


def one_run(out: Path) -> tuple[Path, Path]:
    mcaps = list(out.glob("*.mcap"))
    assert len(mcaps) == 1, mcaps
    return mcaps[0], mcaps[0].with_suffix(".logs")


def test_a_clean_run_records_every_sample(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = write_scenario(tmp_path / "e2e.toml", name="e2e", count=4, duration=15.0)
    out = tmp_path / "logs"
    code = run_mission(
        scenario, time_scale=FAST, out_dir=out, json_only=True, beacons_per_process=3
    )
    result = parse_result(capsys.readouterr().out)
    assert code in (0, 1)
    assert result.strategy == "pursuit"  # the default of [drone] strategy
    assert len(result.final_targets) == 4

    mcap, logs = one_run(out)
    schemas, messages = read_mcap(mcap)
    with open(mcap, "rb") as f:
        meta = {r.name: dict(r.metadata) for r in make_reader(f).iter_metadata()}["rangecover"]
    clock = MissionClock(int(meta["epoch_ns"]), float(meta["time_scale"]))
    ids = load_scenario(scenario).beacon_ids()
    m = "e2e"
    expected = {
        keys.drone_state(m, "d1"): "DroneState",
        keys.drone_estimate(m, "d1"): "DroneEstimate",
    }
    expected[keys.truth_drone(m, "d1")] = "Truth"
    expected[keys.alive(m, "drone", "d1")] = "LivelinessChange"
    expected[keys.alive(m, "recorder", "recorder")] = "LivelinessChange"
    for b in ids:
        expected[keys.beacon_rssi(m, b)] = "RssiSample"
        expected[keys.truth_beacon(m, b)] = "Truth"
        expected[keys.alive(m, "beacon", b)] = "LivelinessChange"
    # Every process logs on log/<role>/<id> (a beacon process under its first beacon).
    for role, ident in (
        ("drone", "d1"),
        ("recorder", "recorder"),
        ("beacon", "b01"),
        ("beacon", "b04"),
    ):
        expected[keys.log(m, role, ident)] = "LogRecord"
    # Beside the raw topics, the Foxglove views under Foxglove's own schema names.
    expected |= {
        fox.TOPIC_POSE: fox.POSE_IN_FRAME,
        fox.TOPIC_TF: fox.FRAME_TRANSFORM,
        fox.TOPIC_PATH: fox.POSES_IN_FRAME,
        fox.TOPIC_TRUE_TARGETS: fox.SCENE_UPDATE,
        fox.TOPIC_ESTIMATED_TARGETS: fox.SCENE_UPDATE,
        fox.TOPIC_CIRCLES: fox.SCENE_UPDATE,
        fox.TOPIC_COVERAGE: "CoverageView",
        fox.TOPIC_LOG: fox.LOG,
    }
    assert schemas == expected

    published = published_counts(logs)
    assert set(published) == set(ids)
    names = sorted(p.name for p in logs.glob("beacon*.log"))
    assert names == ["beacon-b04.log", "beacons-b01-b03.log"]  # 3 beacons per process
    for b in ids:
        samples = [decode(RssiSample, data) for _, _, data in messages[keys.beacon_rssi(m, b)]]
        seqs = [s.seq for s in samples]
        assert seqs == list(range(len(seqs))), f"{b}: seq gaps or reordering"
        assert len(seqs) == published[b], f"{b}: published {published[b]}, recorded {len(seqs)}"
        assert all(  # the publish time: the wall-clock instant of the sample's stamp
            pub == clock.wall_ns_at(s.stamp_ns)
            for (_, pub, _), s in zip(messages[keys.beacon_rssi(m, b)], samples, strict=True)
        )
    states = [decode(DroneState, data) for _, _, data in messages[keys.drone_state(m, "d1")]]
    assert [s.seq for s in states] == list(range(len(states)))
    assert all(s.dropped.get("rssi/lost", 0) == 0 for s in states)
    # The result's final position is the recorded true pose at the end of the mission.
    start_ns = next(st.stamp_ns for st in states if st.mode != "IDLE")
    end_ns = start_ns + round(result.final_time_s * 1e9)
    poses = [decode(Truth, data) for _, _, data in messages[keys.truth_drone(m, "d1")]]
    at_end = [p.position for p in poses if abs(p.stamp_ns - end_ns) < 1_000_000]
    assert at_end and list(at_end[0]) == pytest.approx(list(result.final_position), abs=1e-6)
    # A reading is of the drone where it was at the reading's time (its recorded pose,
    # interpolated between ticks, as the drone tags it): on this noise-free radio, the
    # model at that distance. Carried forward from the newest pose heard at the tick, 0.02-
    # 0.12 dB off at the 90th percentile; only a pose that comes over 0.8 s late still is.
    model = RadioModel.from_config(load_scenario(scenario).radio)
    track = np.array(sorted((p.stamp_ns, *p.position) for p in poses))
    off = []
    for b in ids:
        where = decode(Truth, messages[keys.truth_beacon(m, b)][0][2]).position
        for r in (decode(RssiSample, d) for _, _, d in messages[keys.beacon_rssi(m, b)]):
            x, y, z = (np.interp(r.stamp_ns, track[:, 0], track[:, i]) for i in (1, 2, 3))
            d = math.sqrt((x - where[0]) ** 2 + (y - where[1]) ** 2 + z**2)
            off.append(abs(r.rssi_dbm - model.rssi_dbm(d)))
    exact = float(np.mean(np.array(off) < 1e-6))
    assert exact >= 0.95, f"{exact:.1%} of {len(off)} readings at the drone's pose of their time"


def test_run_reaches_the_quality_of_simulate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Noise-free, the distributed run ends as good as the one-process simulation
    (ratio within 1 %), with the first strategy that converges on the scenario."""
    scenario = write_scenario(tmp_path / "q.toml", name="q", count=4, seed=2, duration=120.0)
    loaded = load_scenario(scenario)
    converging = {}
    for name in sorted(STRATEGIES):
        result = simulate(loaded, name).result
        if result.converged:
            converging[name] = result
            break
    assert converging, f"no strategy of {sorted(STRATEGIES)} converges in simulate"
    ((strategy, sim),) = converging.items()
    code = run_mission(
        scenario, time_scale=FAST, out_dir=tmp_path / "logs", json_only=True, strategy=strategy
    )
    run = parse_result(capsys.readouterr().out)
    assert code == 0 and run.converged and run.strategy == strategy
    assert run.ratio is not None and sim.ratio is not None
    assert run.ratio == pytest.approx(sim.ratio, rel=0.01)
    assert run.covered == sim.covered
    # Coverage judged from the recorded truth (tests/test_coverage.py checks the number on
    # a synthetic recording): both runs end covered, so both have a time to coverage.
    assert run.time_to_coverage_s is not None and sim.time_to_coverage_s is not None
    assert 0.0 <= run.time_to_coverage_s <= run.final_time_s
    assert run.footprint_ratio == pytest.approx(sim.footprint_ratio, rel=0.01)


def test_a_group_declared_walking_found_standing_is_hovered_over_to_the_end(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A standing group declared walking: found standing from the RSSI, hovered over and
    never followed again, to the end of the mission (which runs its whole duration: the
    group may walk on). Two things of the distributed run make it: the moving fit counts
    the tagged pose's error as reading noise (against the 10⁻³ dB floor of this
    noise-free radio alone it trusts no fit, and the detector never tests), and the
    beacons read at the drone's pose of each reading's time (carried forward from the
    newest pose heard, their errors under load read as a walk on: FOLLOWING again
    51-57 s after the hover in 2 of 2 runs of the suite beside a second copy of it)."""
    text = (ROOT / "scenarios" / "declared_walking.toml").read_text()
    scenario = tmp_path / "declared_walking.toml"
    scenario.write_text(text.replace("duration_s = 120.0", "duration_s = 60.0"))
    # At 4, not FAST: a margin for a loaded machine (at 10, beside three busy processes
    # on 2 cores, the drone's loop overran 157-240 of ~450 ticks).
    code = run_mission(scenario, time_scale=4.0, out_dir=tmp_path / "logs", json_only=True)
    run = parse_result(capsys.readouterr().out)
    assert code == 0 and run.covered and run.converged
    assert run.final_time_s == pytest.approx(60.0, abs=0.2)
    mcap, _ = one_run(tmp_path / "logs")
    _, messages = read_mcap(mcap)
    states = [
        decode(DroneState, d) for _, _, d in messages[keys.drone_state("declared-walking", "d1")]
    ]
    # The drone's first state out of IDLE (start may reach it a few ticks after time 0).
    assert next(st.mode for st in states if st.mode != "IDLE") == "FOLLOWING"
    first = next((i for i, st in enumerate(states) if st.goal_reached), None)
    assert first is not None and states[first].mode == "HOVERING"
    walked_on = [st.stamp_ns / NS_PER_S for st in states[first:] if st.mode == "FOLLOWING"]
    assert walked_on == [], f"followed again from {walked_on[0]:.1f} s: a false walk on"
    assert states[-1].mode == "HOVERING" and states[-1].goal_reached


def test_processes_not_up_in_time_are_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = write_scenario(tmp_path / "slow.toml", name="slow", count=3)
    timings = LaunchTimings(ready_timeout_s=0.05)
    code = run_mission(scenario, time_scale=1.0, out_dir=tmp_path / "out", timings=timings)
    err = capsys.readouterr().err
    assert code == 1
    assert "not up after 0.05 s: recorder/recorder (1 of 1 liveliness tokens missing)" in err


def test_bad_launcher_arguments_are_refused(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path / "bad.toml", name="bad")
    with pytest.raises(LaunchArgumentError, match="--time-scale"):
        run_mission(scenario, time_scale=0.0, out_dir=tmp_path)
    with pytest.raises(LaunchArgumentError, match="--beacons-per-process"):
        run_mission(scenario, time_scale=1.0, out_dir=tmp_path, beacons_per_process=0)
    assert list(tmp_path.glob("*.mcap")) == []


# -- the launcher as a process -------------------------------------------------------------
@pytest.fixture
def launchers() -> Iterator[list[subprocess.Popen[bytes]]]:
    started: list[subprocess.Popen[bytes]] = []
    try:
        yield started
    finally:
        for launcher in started:
            leftovers = children_of(launcher.pid)
            kill_group(launcher, grace_s=20)
            if launcher.stdout is not None:
                launcher.stdout.close()
            for pid in leftovers + children_of(launcher.pid):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(pid, signal.SIGKILL)


def launch(
    launchers: list[subprocess.Popen[bytes]],
    scenario: Path,
    out: Path,
    *extra: str,
    json_only: bool = True,
) -> subprocess.Popen[bytes]:
    argv = [sys.executable, "-m", "groundstation", "run", str(scenario), "--out", str(out)]
    if json_only:
        argv.append("--json")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "launcher.err", "wb") as err:
        process = subprocess.Popen(
            [*argv, *extra],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=err,
            start_new_session=True,
        )
    launchers.append(process)
    return process


def stderr_of(out: Path) -> str:
    return (out / "launcher.err").read_text(errors="replace")


def test_two_missions_side_by_side_do_not_cross_talk(
    tmp_path: Path, launchers: list[subprocess.Popen[bytes]]
) -> None:
    # The same mission name (the same key space) on purpose: only the transport separates them.
    scenario = write_scenario(tmp_path / "twin.toml", name="twin", count=3, duration=10.0)
    runs = {
        seed: launch(
            launchers,
            scenario,
            tmp_path / f"out{seed}",
            "--time-scale",
            str(FAST),
            "--seed",
            str(seed),
        )
        for seed in (1, 2)
    }
    for seed, process in runs.items():
        out, _ = process.communicate(timeout=120)
        assert process.returncode in (0, 1), stderr_of(tmp_path / f"out{seed}")
        parse_result(out)
        mcap, logs = one_run(tmp_path / f"out{seed}")
        _, messages = read_mcap(mcap)
        truth = {b.id: b.position for b in load_scenario(scenario, seed).beacons}
        published = published_counts(logs)
        for b, position in truth.items():
            seen = {decode(Truth, d).position for _, _, d in messages[keys.truth_beacon("twin", b)]}
            assert seen == {position}, f"mission {seed} recorded another mission's {b}"
            seqs = [decode(RssiSample, d).seq for _, _, d in messages[keys.beacon_rssi("twin", b)]]
            assert seqs == list(range(published[b]))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_an_interrupted_launcher_leaves_no_process_behind(
    tmp_path: Path, launchers: list[subprocess.Popen[bytes]], sig: signal.Signals
) -> None:
    """SIGINT: the launcher stops everything itself. SIGKILL: it cannot, and each child
    stops on its own (parent-death signal), the recorder finishing its file."""
    scenario = write_scenario(tmp_path / "int.toml", name="int", count=3, duration=600.0)
    launcher = launch(launchers, scenario, tmp_path / "out", json_only=False)
    children = wait_for(
        "the launcher's 5 processes",
        lambda: len(children_of(launcher.pid)) == 5 and children_of(launcher.pid),
        60,
    )
    out = tmp_path / "out"
    wait_for("the mission to start", lambda: "mode NAVIGATING" in stderr_of(out), 60)
    mcap = one_run(out)[0]
    launcher.send_signal(sig)
    launcher.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert launcher.returncode == 1, stderr_of(out)
        assert "error: interrupted" in stderr_of(out)
    else:
        assert launcher.returncode == -signal.SIGKILL

    def running() -> list[str]:
        states = []
        for pid in children:
            with contextlib.suppress(OSError):
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
                if state != "Z":  # a zombie has ended, only not yet been reaped
                    argv = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
                    states.append(f"{pid}:{state}:{argv[:100].decode()}")
        return states

    with contextlib.suppress(AssertionError):
        wait_for("every child to end", lambda: not running(), 30)
    stuck = running()
    if stuck:
        for item in stuck:
            os.kill(int(item.split(":")[0]), signal.SIGUSR1)
        time.sleep(1)
        logs = "\n".join(p.read_text()[-3000:] for p in (mcap.with_suffix(".logs")).glob("*.log"))
        raise AssertionError(f"{stuck}\n{logs}")
    schemas, _ = read_mcap(mcap)  # finished cleanly: the official reader takes it
    assert keys.drone_state("int", "d1") in schemas


def test_a_dead_child_stops_the_mission(
    tmp_path: Path, launchers: list[subprocess.Popen[bytes]]
) -> None:
    scenario = write_scenario(tmp_path / "dead.toml", name="dead", count=3, duration=600.0)
    launcher = launch(launchers, scenario, tmp_path / "out")
    wait_for("the launcher's 5 processes", lambda: len(children_of(launcher.pid)) == 5, 60)

    def drone_pid() -> int | None:
        for pid in children_of(launcher.pid):
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if b"drone" in argv:
                return pid
        return None

    os.kill(wait_for("the drone process", drone_pid, 30), signal.SIGKILL)
    launcher.communicate(timeout=60)
    err = stderr_of(tmp_path / "out")
    assert launcher.returncode == 1, err
    assert "process drone" in err and "exited with code -9" in err
    assert children_of(launcher.pid) == []
