"""A recording holds every flag that changed its mission, and ``simulate FILE.mcap`` /
``run FILE.mcap`` fly that mission again from the recording alone (real processes,
real Zenoh, real MCAP files read with the official reader)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.analysis.analyze import analyze_file
from groundstation.cli import main as cli_main
from tests.mission_harness import write_scenario

pytestmark = pytest.mark.timeout(180)


def metadata_and_scenario(path: Path) -> tuple[dict[str, str], bytes]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}["rangecover"]
        attached = [a.data for a in reader.iter_attachments() if a.name.endswith(".toml")]
    assert len(attached) == 1
    return meta, bytes(attached[0])


def flat(points: list[list[float]]) -> list[float]:
    return [v for p in sorted(points) for v in p]


def only_mcap(folder: Path) -> Path:
    found = list(folder.glob("*.mcap"))
    assert len(found) == 1, found
    return found[0]


def test_overrides_are_recorded_and_the_recording_flies_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = write_scenario(tmp_path / "rp.toml", name="rp", count=4, duration=10.0)
    flags = ["--strategy", "paper", "--seed", "3", "--time-scale", "20"]
    code = cli_main(["run", str(scenario), *flags, "--out", str(tmp_path / "a"), "--json"])
    assert code in (0, 1)
    first = json.loads(capsys.readouterr().out)
    assert first["strategy"] == "paper"
    recording = only_mcap(tmp_path / "a")
    meta, attached = metadata_and_scenario(recording)
    overrides = json.loads(meta["overrides"])
    assert overrides["strategy"] == "paper" and overrides["seed"] == "3"
    assert float(overrides["time_scale"]) == 20.0
    assert attached == scenario.read_bytes()

    metrics = analyze_file(recording, tmp_path / "analysis")
    assert metrics["strategy"] == "paper" and metrics["overrides"]["seed"] == "3"

    # simulate FILE.mcap == simulate with the same flags; the seed changed the targets
    assert cli_main(["simulate", str(recording), "--json"]) in (0, 1)
    again = json.loads(capsys.readouterr().out)
    assert cli_main(
        ["simulate", str(scenario), "--strategy", "paper", "--seed", "3", "--json"]
    ) in (
        0,
        1,
    )
    assert again == json.loads(capsys.readouterr().out)
    cli_main(["simulate", str(scenario), "--json"])
    default = json.loads(capsys.readouterr().out)
    assert default["strategy"] != "paper" and default["final_targets"] != again["final_targets"]
    assert flat(again["final_targets"]) == pytest.approx(flat(first["final_targets"]), abs=1e-9)

    # run FILE.mcap: the same scenario, the same overrides, recorded again
    assert cli_main(["run", str(recording), "--out", str(tmp_path / "b"), "--json"]) in (0, 1)
    rerun = json.loads(capsys.readouterr().out)
    assert rerun["strategy"] == "paper"
    assert flat(rerun["final_targets"]) == pytest.approx(flat(first["final_targets"]), abs=1e-9)
    meta_b, attached_b = metadata_and_scenario(only_mcap(tmp_path / "b"))
    assert attached_b == attached
    assert json.loads(meta_b["overrides"]) == overrides


def test_a_recording_without_scenario_cannot_be_flown(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from groundstation.recording.writer import McapSink

    path = tmp_path / "bare.mcap"
    with McapSink(path, flush_interval_s=None):
        pass
    assert cli_main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no scenario attachment" in err[0]
