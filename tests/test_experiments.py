"""``python -m groundstation experiment``: report and figures on a tiny configuration, the
same numbers for any number of workers, every name, bad input exits 2 with one line."""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.experiments.common import ExperimentError, Figures, Settings, clean
from groundstation.experiments.executor import Runner
from groundstation.experiments.report import IN_ALL, NAMES
from groundstation.experiments.runs import (
    StaticTask,
    lower_bound_s,
    run_static,
    target_switches,
)
from groundstation.experiments.targets import key_figures
from shared import clock
from shared.stats import percentile
from tests.mission_harness import run_module
from tests.test_plots import assert_png_with_content

pytestmark = pytest.mark.pure

SECTION_TITLES = {
    "table3": "Table 3",
    "fig4": "Fig. 4",
    "fig5": "Figs. 5 and 6",
    "fig7": "Figs. 7 and 8",
    "noise": "Shadowing noise",
}


def _figures(markdown: str) -> list[str]:
    return re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", markdown)


@pytest.fixture(scope="module")
def all_quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``experiment all --quick`` on 2 workers (the pool of worker processes)."""
    out = tmp_path_factory.mktemp("all")
    assert main(["experiment", "all", "--out", str(out), "--quick", "--workers", "2"]) == 0
    return out


def test_all_writes_every_section_its_figures_and_the_key_figures(all_quick: Path) -> None:
    text = (all_quick / "all.md").read_text(encoding="utf-8")
    for title in SECTION_TITLES.values():
        assert f"## {title}" in text
    assert "## Key figures against the strategy targets" in text
    assert "wall time:" in text
    figures = _figures(text)
    assert len(figures) >= 8
    for name in figures:
        assert_png_with_content(all_quick / name)
    data = json.loads((all_quick / "all.json").read_text(encoding="utf-8"))
    assert set(data["sections"]) == set(IN_ALL)
    assert data["strategies"] == ["paper", "pursuit"]
    # Both strategies ran the same groups (same seeds, same optimum).
    runs = data["sections"]["table3"]["runs"]
    by_strategy: dict[str, list[Any]] = {}
    for r in runs:
        by_strategy.setdefault(r["strategy"], []).append((r["m"], r["seed"], r["welzl_radius_m"]))
    assert by_strategy["paper"] == by_strategy["pursuit"]
    assert len(by_strategy["paper"]) == 4  # quick: m = 10, 20 × 2 seeds


@pytest.mark.parametrize("name", list(IN_ALL))
def test_each_name_alone_gives_its_section_with_the_same_numbers(
    name: str, all_quick: Path, tmp_path: Path
) -> None:
    """One worker here, two in ``all``: the numbers do not depend on the pool."""
    assert main(["experiment", name, "--out", str(tmp_path), "--quick", "--workers", "1"]) == 0
    text = (tmp_path / f"{name}.md").read_text(encoding="utf-8")
    assert f"## {SECTION_TITLES[name]}" in text
    figures = _figures(text)
    assert figures
    for f in figures:
        assert_png_with_content(tmp_path / f)
    alone = json.loads((tmp_path / f"{name}.json").read_text(encoding="utf-8"))
    together = json.loads((all_quick / "all.json").read_text(encoding="utf-8"))
    assert alone["sections"][name] == together["sections"][name]


def test_a_fixed_seed_gives_fixed_numbers() -> None:
    task = StaticTask("pursuit", 10, 1, 0.0, 40.0)
    first, second = run_static(task), run_static(task)
    assert first == second
    # The default strategy on a small noise-free group: converged, near the optimum.
    assert first.converged
    assert first.ratio <= 1.02
    paper = run_static(StaticTask("paper", 10, 1, 0.0, 40.0))
    assert paper.welzl_radius_m == first.welzl_radius_m
    assert paper.ratio > first.ratio


def test_seeds_option_sets_the_number_of_runs(tmp_path: Path) -> None:
    assert main(["experiment", "table3", "--out", str(tmp_path), "--seeds", "1", "--quick"]) == 0
    data = json.loads((tmp_path / "table3.json").read_text(encoding="utf-8"))
    runs = data["sections"]["table3"]["runs"]
    assert {r["seed"] for r in runs} == {1}
    assert len(runs) == 4  # 2 strategies × m = 10, 20


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return run_module("groundstation", "experiment", *args)


def test_unknown_name_exits_2_with_one_line_naming_the_known_ones(tmp_path: Path) -> None:
    proc = _cli("table4", "--out", str(tmp_path))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "table4" in lines[0]
    for name in NAMES:
        assert name in lines[0]
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("option", "value"), [("--seeds", "0"), ("--workers", "0"), ("--seeds", "-3")]
)
def test_bad_counts_exit_2_naming_the_option(option: str, value: str, tmp_path: Path) -> None:
    code = main(["experiment", "fig4", "--out", str(tmp_path), option, value])
    assert code == 2
    assert not (tmp_path / "fig4.md").exists()


def test_bad_option_error_names_option_and_rule() -> None:
    with pytest.raises(ExperimentError, match=r"--workers = 0: must be >= 1"):
        Runner(0)


# --- pure parts -----------------------------------------------------------------------


def test_lower_bound_is_straight_line_plus_initial_turn() -> None:
    # Facing -y, goal straight ahead 5 m: no turn.
    assert lower_bound_s((0, 0), 1.5 * math.pi, (0, -5), 0.5, 1.0) == pytest.approx(10.0)
    # Goal behind: a half turn first.
    assert lower_bound_s((0, 0), 1.5 * math.pi, (0, 5), 0.5, 1.0) == pytest.approx(10.0 + math.pi)
    # A quarter turn to the left (from -y to +x is +90°).
    assert lower_bound_s((0, 0), 1.5 * math.pi, (4, 0), 0.5, 2.0) == pytest.approx(
        8.0 + math.pi / 4
    )
    assert lower_bound_s((1, 1), 0.0, (1, 1), 0.5, 1.0) == 0.0


def test_target_switches_ignore_flicker() -> None:
    seq: list[str | None] = [None, "a", "a", "b", "a", "b", "b", "b", "c"]
    assert target_switches(seq, 1) == (3, 4, 5, 8)
    assert target_switches(seq, 2) == (5,)
    assert target_switches([None, None], 3) == ()


def test_percentile_matches_numpy() -> None:
    values = list(np.random.default_rng(5).normal(size=37))
    for q in (0.0, 50.0, 95.0, 100.0):
        assert percentile(values, q) == pytest.approx(float(np.percentile(values, q)))
    assert math.isnan(percentile([], 50.0))
    # The loop statistics use the same definition, in whole nanoseconds.
    ns = [5, 1, 4, 2]
    assert clock.percentile(ns, 50.0) == round(percentile(ns, 50.0)) == 3
    assert clock.percentile(ns, 95.0) == round(float(np.percentile(ns, 95.0)))
    assert clean({"a": (1.0000000001, math.nan)}) == {"a": [1.0, None]}


def test_settings_count() -> None:
    assert Settings().count(50, 2) == 50
    assert Settings(quick=True).count(50, 2) == 2
    assert Settings(seeds=7, quick=True).count(50, 2) == 7


def test_key_figures_judge_shares_from_below_and_ratios_from_above() -> None:
    from groundstation.experiments.runs import StaticOutcome
    from groundstation.experiments.table3 import Table3Data, Table3Plan

    def outcome(strategy: str, ratio: float, converged: bool) -> StaticOutcome:
        return StaticOutcome(
            StaticTask(strategy, 10, 1), ratio, converged, 10.0 if converged else None, 10.0,
            (0.0, 0.0), ratio, (0.0, 0.0), 1.0, 10.0,
        )  # fmt: skip

    data = Table3Data(
        Table3Plan((10,), 1, 40.0),
        (outcome("paper", 1.3, False), outcome("pursuit", 1.001, True)),
    )
    converged, ratio, time_over = key_figures(data, None, None)
    assert converged.met == {"paper": False, "pursuit": True}
    assert ratio.met == {"paper": False, "pursuit": True}
    assert time_over.met == {"paper": None, "pursuit": True}


def test_a_missing_scenario_file_is_named(tmp_path: Path) -> None:
    from groundstation.experiments.runs import CaseTask, case_scenario

    with pytest.raises(ExperimentError, match=r"nope\.toml.*is not a file"):
        case_scenario(CaseTask(str(tmp_path / "nope.toml"), "paper"))


def test_the_motion_report_counts_false_detections_and_names_missing_events(
    tmp_path: Path,
) -> None:
    from groundstation.experiments import motion

    p = motion.MotionPlan(seeds=2)

    noisy_view = {motion.STOP_AND_GO: 0.3, motion.FIG7: 0.5, motion.STRAGGLER: 0.7}

    def outcome(task: motion.MotionTask) -> motion.MotionOutcome:
        noisy = task.sigma_db is not None
        view = noisy_view.get(task.case, 0.9) + (0.2 if task.after_stop == "cover" else 0.0)
        return motion.MotionOutcome(
            task,
            in_view_share=view if noisy else 1.0,
            footprint_ratio_mean=1.2 if noisy else 1.05,
            stop_to_hover_s=None if noisy else 11.0,
            start_to_follow_s=3.0,
            treated_moving=task.case == "static" and task.seed == 2,
        )

    data = motion.MotionData(p, tuple(outcome(t) for t in motion.tasks(p)))
    section = motion.render(data, Figures(tmp_path))
    rows = [line for line in section.markdown.splitlines() if line.startswith("| p")]
    labels = ["paper", "pursuit", "pursuit, after_stop = cover"]
    assert [r.strip("|").split("|")[0].strip() for r in rows] == labels
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "11.0 s (max 11.0 s)" and cells[2] == "never"
        assert cells[5] == "1 of 2"
        # in view, noise-free / 2 dB, of stop-and-go, fig7 and the straggler in turn (the
        # after_stop = cover row from its own runs)
        more = 20 if cells[0] == labels[2] else 0
        assert cells[6] == f"100 % (min 100 %) / {30 + more} % (min {30 + more} %)"
        assert cells[8] == f"100 % (min 100 %) / {50 + more} % (min {50 + more} %)"
        assert cells[10] == f"100 % (min 100 %) / {70 + more} % (min {70 + more} %)"
    assert set(section.data["runs"]) == set(labels)
    runs = section.data["runs"]["pursuit"]
    assert sum(r["treated_moving"] for r in runs) == 1
