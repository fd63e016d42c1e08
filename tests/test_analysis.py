"""``analyze``: a synthetic recording with known geometry gives the known metrics (see
tests/synthetic.py); several files give a comparison; ``--rerun`` runs the current
estimator open loop; bad input is one line and exit 2; foreign topics are named."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from groundstation.analysis.analyze import PLOT_FILES, analyze_file, run_analyze
from groundstation.cli import main as cli_main
from groundstation.recording.writer import McapSink, RawSchema
from shared.messages import RssiSample, encode
from shared.result import result_json
from tests.mission_harness import run_module
from tests.synthetic import l_shaped, write_mission
from tests.test_plots import assert_png_with_content

STEP_S = 0.1


@pytest.fixture(scope="module")
def analysed(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    tmp = tmp_path_factory.mktemp("analysis")
    path = write_mission(tmp / "syn.mcap")
    out = tmp / "out"
    metrics = analyze_file(path, out)
    return metrics, out


def test_convergence_and_final_geometry(analysed: tuple[dict[str, Any], Path]) -> None:
    m, _ = analysed
    assert m["mission"] == "syn"
    assert m["converged"] is True
    assert m["time_to_converge_s"] == pytest.approx(12.0)
    # ratio = max(1 - y, hypot(2, y)) / 2 <= 1.1 from |y| <= sqrt(0.84): t = 12 - 2 sqrt(0.84)
    assert m["time_within_10pct_s"] == pytest.approx(12 - 2 * math.sqrt(0.84), abs=STEP_S)
    final = m["final"]
    assert final["radius_m"] == pytest.approx(2.0)
    assert final["optimal_radius_m"] == pytest.approx(2.0)
    assert final["optimal_center"] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert final["ratio"] == pytest.approx(1.0)
    assert final["covered"] is True
    assert m["ratio"]["min"] == pytest.approx(1.0)
    assert m["ratio"]["after_convergence"]["max"] == pytest.approx(1.0)


def test_coverage_and_tracking(analysed: tuple[dict[str, Any], Path]) -> None:
    m, _ = analysed
    # the mission ends at the goal (13 s; the file goes on to 20 s): every target in the
    # 5 m footprint from y = -4 (t = 4 s) on
    assert (m["start_s"], m["duration_s"]) == (0.0, pytest.approx(13.0))
    assert m["coverage_share"] == pytest.approx(9 / 13, abs=STEP_S / 13)
    assert m["time_to_coverage_s"] == pytest.approx(4.0, abs=STEP_S)
    assert m["tracking_error_m"]["max"] == pytest.approx(0.0, abs=1e-9)
    assert m["estimate_error_m"]["after_convergence"]["mean"] == pytest.approx(0.1)
    assert m["estimate_error_m"]["final"] == pytest.approx(0.1)


def test_beacon_rates_losses_and_delays(analysed: tuple[dict[str, Any], Path]) -> None:
    m, _ = analysed
    per = m["beacons"]["per_beacon"]
    # RSSI stamped within the mission (0-13 s, the goal) only; the file goes on to 20 s
    assert {b: p["received"] for b, p in per.items()} == {"b1": 131, "b2": 129, "b3": 132}
    assert {b: p["lost"] for b, p in per.items()} == {"b1": 0, "b2": 2, "b3": 0}
    assert {b: p["duplicates"] for b, p in per.items()} == {"b1": 0, "b2": 0, "b3": 1}
    assert per["b1"]["rate_hz"] == pytest.approx(10.0)
    assert m["beacons"]["lost"] == 2
    assert m["delivery_delay_ms"]["median"] == pytest.approx(2.0)
    assert m["delivery_delay_ms"]["max"] == pytest.approx(2.0)
    assert m["recorder_dropped"] == {"decode": "0"}
    assert m["scenario_source"] == "attached syn.toml"
    assert m["skipped_topics"] is None


def test_files_written(analysed: tuple[dict[str, Any], Path]) -> None:
    m, out = analysed
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["time_to_converge_s"] == m["time_to_converge_s"]
    assert len(on_disk["series"]["t"]) <= 200
    report = (out / "report.md").read_text()
    assert report.startswith("# Mission syn")
    assert "| time to converge | 12.00 s |" in report
    for name in PLOT_FILES:
        assert_png_with_content(out / name)
        assert f"]({name})" in report


def test_rerun_runs_the_current_estimator_open_loop(tmp_path: Path) -> None:
    path = write_mission(tmp_path / "l.mcap", flight=l_shaped, foxglove=False)
    metrics = analyze_file(path, tmp_path / "out", rerun=True)
    rerun = metrics["rerun"]
    assert rerun["final_placed"] == 3
    assert rerun["final_mean_error_m"] < 0.01  # noise-free ranges, a path with a turn
    assert rerun["recorded_final_mean_error_m"] == pytest.approx(0.1)
    assert (tmp_path / "out" / "rerun_error.png").is_file()
    assert "Open-loop rerun" in (tmp_path / "out" / "report.md").read_text()


def add_foreign(sink: McapSink) -> None:
    sink.write("/other/robot/odom", RawSchema("nav_msgs/Odometry", b"{}"), b"{}", 1, 1)
    payload = encode(RssiSample(beacon="b9", seq=0, stamp_ns=0, rssi_dbm=-50.0))
    sink.write("rangecover/syn/beacon/b9/rssi", RawSchema("SomethingElse", b"{}"), payload, 1, 1)


def test_foreign_topics_are_skipped_and_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_mission(tmp_path / "f.mcap", extra=add_foreign, foxglove=False)
    assert run_analyze([path], tmp_path / "out") == 0
    err = capsys.readouterr().err
    assert "skipping 2 foreign topic(s)" in err
    assert "/other/robot/odom" in err
    assert "rangecover/syn/beacon/b9/rssi (schema 'SomethingElse', expected RssiSample)" in err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "b9" not in metrics["beacons"]["per_beacon"]


def test_several_files_give_a_comparison(tmp_path: Path) -> None:
    a = write_mission(tmp_path / "a" / "run.mcap", foxglove=False)
    b = write_mission(tmp_path / "b" / "run.mcap", flight=l_shaped, foxglove=False)
    out = tmp_path / "cmp"
    assert cli_main(["analyze", str(a), str(b), "--out", str(out)]) == 0
    table = (out / "comparison.md").read_text().splitlines()
    assert table[0] == "# Comparison"
    assert len([line for line in table if line.startswith("| run.mcap")]) == 2
    rows = json.loads((out / "comparison.json").read_text())
    assert [r["file"] for r in rows] == [str(a), str(b)]
    assert (out / "run" / "report.md").is_file() and (out / "run_2" / "report.md").is_file()


def test_the_span_starts_out_of_idle_and_ends_at_the_goal_or_the_duration(tmp_path: Path) -> None:
    from groundstation.analysis.load import MissionData
    from groundstation.analysis.metrics import mission_span
    from shared.scenario import parse_scenario

    doc = {"mission": {"duration_s": 5.0}, "targets": {"count": 2}}
    data = MissionData(tmp_path, "m", {}, parse_scenario(doc), "", 0)
    for k in range(100):
        data.state_ns.append(k * 100_000_000)
        data.state_mode.append("IDLE" if k < 20 else "NAVIGATING")
        data.state_goal.append(0)
    span = mission_span(data)
    assert span is not None and not span.goal
    assert (span.start, span.end) == (pytest.approx(2.0), pytest.approx(7.0))
    data.state_goal[50] = 1
    span = mission_span(data)
    assert span is not None and span.goal and span.end == pytest.approx(5.0)
    # a group seen walking is flown on to the duration: the goal counts at the end only
    for k in range(20, 40):
        data.state_mode[k] = "FOLLOWING"
    span = mission_span(data)
    assert span is not None and not span.goal and span.end == pytest.approx(7.0)
    for k in range(50, 100):
        data.state_goal[k] = 1
    span = mission_span(data)
    assert span is not None and span.goal and span.end == pytest.approx(7.0)


def test_a_recording_with_a_strangers_goal_state_is_not_converged(tmp_path: Path) -> None:
    """tests/synthetic.py's mission converges; a stranger's well-formed state on the
    drone's key (HOVERING, goal reached, stamped between two of the drone's ticks) makes
    the states not all the drone's: `analyze` says so and does not call it converged."""
    from groundstation.analysis.load import load_mission
    from groundstation.analysis.metrics import compute_metrics, mission_span
    from shared.messages import DroneState

    data = load_mission(write_mission(tmp_path / "syn.mcap"))
    span = mission_span(data)
    assert span is not None and span.goal and span.second_writer is None
    forged = DroneState(
        drone="d1", seq=31, stamp_ns=3_050_000_000, position=(0.0, 0.0, 5.0), heading_rad=0.0,
        speed_mps=0.0, mode="HOVERING", goal_reached=True,
    )  # fmt: skip
    data.add_state(forged, encode(forged))
    span = mission_span(data)
    assert span is not None and not span.goal
    metrics = compute_metrics(data, span, None)
    assert not metrics["converged"] and "seq 31" in metrics["second_writer"]


def only_foreign(path: Path) -> Path:
    with McapSink(path, flush_interval_s=None) as sink:
        sink.write("/ros/odom", RawSchema("nav_msgs/Odometry", b"{}"), b"{}", 1, 1)
    return path


@pytest.mark.parametrize("kind", ["empty", "text", "truncated", "foreign-only", "missing"])
def test_bad_input_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    path = tmp_path / "bad.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("a,b,c\n1,2,3\n")
    elif kind == "truncated":
        data = write_mission(tmp_path / "ok.mcap", foxglove=False).read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "foreign-only":
        only_foreign(path)
    assert cli_main(["analyze", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(path) in err[0]


def test_bad_input_from_the_command_line_has_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    data = write_mission(tmp_path / "ok.mcap", foxglove=False).read_bytes()
    path.write_bytes(data[:-10])
    result = run_module("groundstation", "analyze", str(path), timeout_s=60)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "recover" in result.stderr and len(result.stderr.strip().splitlines()) == 1


RECORDING_FACTS = ("file", "messages", "start_s")
"""Facts of the file, not of the mission: its name, its size, and where in it the mission
starts (mission time as recorded)."""


def assert_same_numbers(a: Any, b: Any, where: str = "metrics") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for key in a:
            assert_same_numbers(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_numbers(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, abs=1e-6), where
    else:
        assert a == b, where


def test_a_mission_started_30_s_after_bring_up_has_the_same_metrics(tmp_path: Path) -> None:
    at_once = analyze_file(write_mission(tmp_path / "now" / "syn.mcap"), tmp_path / "a")
    late = analyze_file(write_mission(tmp_path / "late" / "syn.mcap", idle_s=30.0), tmp_path / "b")
    assert (at_once["start_s"], late["start_s"]) == (0.0, pytest.approx(30.0))
    assert late["messages"] > at_once["messages"]
    for fact in RECORDING_FACTS:
        at_once.pop(fact), late.pop(fact)
    assert late["time_to_converge_s"] == pytest.approx(12.0)
    assert late["final"]["time_s"] == pytest.approx(13.0)
    assert late["beacons"]["lost"] == 2 and late["beacons"]["duplicates"] == 1
    assert_same_numbers(at_once, late)


def test_the_launcher_reads_the_same_result_from_a_late_start(tmp_path: Path) -> None:
    from groundstation.recording.readback import read_mission

    results = []
    for idle in (0.0, 30.0):
        path = write_mission(tmp_path / f"idle{idle:g}" / "syn.mcap", idle_s=idle)
        result, facts = read_mission(
            path,
            "syn",
            "d1",
            duration_s=20.0,
            period_s=0.1,
            camera_fov_rad=math.pi / 2,
            strategy="x",
        )
        assert result is not None and facts.span is not None
        assert facts.span.start_ns == round(idle * 1e9)
        results.append(result)
    assert results[1].time_to_converge_s == pytest.approx(12.0)
    assert_same_numbers(json.loads(result_json(results[0])), json.loads(result_json(results[1])))


def test_the_parts_of_a_split_recording_are_one_mission(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    whole = analyze_file(write_mission(tmp_path / "one" / "syn.mcap"), tmp_path / "a")
    write_mission(tmp_path / "split" / "syn.mcap", split_s=6.0)
    parts = sorted((tmp_path / "split").glob("syn_*.mcap"))
    assert len(parts) == 4
    by_folder, by_files = tmp_path / "by-folder", tmp_path / "by-files"
    assert cli_main(["analyze", str(tmp_path / "split"), "--out", str(by_folder)]) == 0
    assert "(4 parts)" in capsys.readouterr().out
    shuffled = [str(p) for p in reversed(parts)]
    assert cli_main(["analyze", *shuffled, "--out", str(by_files)]) == 0
    assert not (by_files / "comparison.md").exists()
    for out in (by_folder, by_files):
        split = json.loads((out / "metrics.json").read_text())
        assert split.pop("parts") == [str(p) for p in parts]
        assert split.pop("file") == str(parts[0])
        expected = json.loads(json.dumps(whole))  # as written: tuples become lists
        expected.pop("file")
        assert_same_numbers(expected, split)
