"""``python -m bench``: options after one name go to it; bad ones are refused (exit 2); the
field-paths benchmark's paths and judging."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.__main__ import main

pytestmark = pytest.mark.pure


def test_options_need_exactly_one_benchmark(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["channel", "welzl", "--seeds", "2"]) == 2
    assert "exactly one benchmark" in capsys.readouterr().err
    assert main(["nope"]) == 2


@pytest.mark.parametrize("option", ["--seeds", "--workers"])
def test_channel_refuses_a_count_below_one(option: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["channel", option, "0"])
    assert exc.value.code == 2
    assert f"{option}: 0: must be >= 1" in capsys.readouterr().err


def test_channel_takes_only_channels_it_has(capsys: pytest.CaptureFixture[str]) -> None:
    from bench.channel import _args

    assert _args(["--channels", "paper σ 2 dB, hard"]).channels == ("paper σ 2 dB", "hard")
    with pytest.raises(SystemExit) as exc:
        main(["channel", "--channels", "paper σ 2 dB,σ 3"])
    assert exc.value.code == 2
    assert "'σ 3': not one of 'paper σ 0 dB'" in capsys.readouterr().err


def test_a_benchmark_named_alone_parses_no_option(monkeypatch: pytest.MonkeyPatch) -> None:
    # ``python -m bench channel``: the benchmark's parser sees [], not this program's argv
    seen: list[list[str]] = []
    import bench.channel

    monkeypatch.setattr(bench.channel, "main", lambda argv=None: seen.append(argv))
    monkeypatch.setattr("sys.argv", ["bench", "channel"])
    assert main(["channel"]) == 0
    assert seen == [[]]


def test_options_to_a_benchmark_without_any_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["welzl", "--seeds", "2"]) == 2
    assert "takes no options" in capsys.readouterr().err


def test_field_paths_spiral_sweeps_the_circle_with_laps_two_metres_apart() -> None:
    from bench.field_paths import LAP_GAP_M, SPEED_MPS, _spiral

    path = _spiral(4.0, 2.0)
    points = np.array([path(0.1 * k) for k in range(6000)])
    rho = np.hypot(points[:, 0], points[:, 1])
    assert rho.min() == pytest.approx(1.0, abs=0.05) and rho.max() == pytest.approx(5.0, abs=0.05)
    assert np.all(points[:, 2] == 2.0)
    step = np.hypot(*np.diff(points[:, :2], axis=0).T)
    assert np.median(step) == pytest.approx(0.1 * SPEED_MPS, rel=0.02)
    # one lap outward grows the radius by the lap gap
    angle = np.unwrap(np.arctan2(points[:, 1], points[:, 0]))
    at = int(np.argmin(np.abs(rho[:1000] - 2.0)))
    later = int(np.argmin(np.abs(angle - angle[at] - 2.0 * math.pi)))
    assert rho[later] - rho[at] == pytest.approx(LAP_GAP_M, rel=0.05)


def test_field_paths_judges_every_target_of_the_group() -> None:
    from bench.field_paths import PathTask, run_path

    out = run_path(PathTask("spiral 2 m", 4, 1, 30.0))
    assert out.errors_m.shape == (4,) and np.isfinite(out.errors_m).all()
    assert np.isfinite(out.mahalanobis2).all() and (out.mahalanobis2 >= 0).all()
