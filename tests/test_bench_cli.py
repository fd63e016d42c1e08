"""``python -m bench``: options after one name go to it; bad ones are refused (exit 2)."""

from __future__ import annotations

import pytest

from bench.__main__ import main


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
