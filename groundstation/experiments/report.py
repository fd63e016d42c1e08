"""``python -m groundstation experiment NAME --out DIR``: the paper's evaluation, regenerated.

NAME is one of :data:`NAMES`: ``table3`` (static groups, m = 10…60, many seeds),
``fig4`` (targets on the smallest circle), ``fig5`` (Figs. 5–6), ``fig7`` (Figs. 7–8,
moving targets), ``motion`` (motion found from the RSSI: stop and go, false detections,
in view), ``noise`` (shadowing σ = 0…4 dB), ``channel`` (the paper's channel
and field radios), or ``all`` (all but ``channel``). Both strategies run side
by side (``paper``: Algorithm 1 as written; ``pursuit``: the default). Output in DIR:
``NAME.md`` (the report, with the key figures against the strategy targets), ``NAME.json``
(its numbers, every run; no timings, so that it is the same for any number of workers)
and PNG figures named after their experiment. The work runs on ``--workers`` processes
with a progress bar per experiment on stderr (or, with ``--scheduler ADDRESS``, on an
existing ``dask.distributed`` cluster: :mod:`groundstation.experiments.executor`).
"""

from __future__ import annotations

import json
import subprocess
import time
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any

from groundstation.experiments import channel, fig4, fig5, fig7, motion, noise, table3
from groundstation.experiments.common import (
    Experiment,
    ExperimentError,
    Figures,
    Section,
    Settings,
    clean,
)
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import STRATEGIES
from groundstation.experiments.targets import KeyFigure, key_figures, key_markdown

EXPERIMENTS: dict[str, Experiment[Any, Any]] = {
    e.name: e
    for e in (
        table3.EXPERIMENT,
        fig4.EXPERIMENT,
        fig5.EXPERIMENT,
        fig7.EXPERIMENT,
        motion.EXPERIMENT,
        noise.EXPERIMENT,
        channel.EXPERIMENT,
    )
}
NAMES: tuple[str, ...] = (*EXPERIMENTS, "all")
IN_ALL: tuple[str, ...] = tuple(n for n in EXPERIMENTS if n not in ("channel", "motion"))
"""What ``all`` runs: the paper's evaluation (``channel``, 1 500 missions of 400 s at its
default size, and ``motion`` run when named)."""


class UnknownExperimentError(ExperimentError):
    def __init__(self, name: str) -> None:
        super().__init__("NAME", name, f"unknown experiment (known: {', '.join(NAMES)})")


@dataclass(frozen=True)
class Report:
    name: str
    markdown: Path
    json: Path
    figures: tuple[Path, ...]
    sections: tuple[Section, ...]
    key_figures: tuple[KeyFigure, ...]
    runs: int
    """Simulations and geometry tasks actually computed."""
    cpu_s: float
    wall_s: float


def make_report(
    name: str,
    out_dir: Path,
    settings: Settings,
    runner: Runner,
    command: str | None = None,
) -> Report:
    """Run experiment ``name`` (or ``all``) with ``runner`` and write its report in ``out_dir``."""
    if name not in NAMES:
        raise UnknownExperimentError(name)
    if settings.seeds is not None and settings.seeds < 1:
        raise ExperimentError("--seeds", settings.seeds, "must be >= 1")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExperimentError("--out", str(out_dir), f"cannot be created: {exc.strerror}") from None
    names = list(IN_ALL) if name == "all" else [name]
    start = time.perf_counter()
    sections: list[Section] = []
    data: dict[str, Any] = {}
    for n in names:
        t0 = time.perf_counter()
        section, data[n] = EXPERIMENTS[n].run(settings, runner, Figures(out_dir))
        sections.append(replace(section, wall_s=time.perf_counter() - t0))
    keys = key_figures(data.get("table3"), data.get("noise"), data.get("fig7"))
    wall = time.perf_counter() - start
    md_path = out_dir / f"{name}.md"
    json_path = out_dir / f"{name}.json"
    md_path.write_text(
        _markdown(name, sections, keys, settings, runner, wall, command), encoding="utf-8"
    )
    payload = {
        "experiment": name,
        "settings": {"seeds": settings.seeds, "quick": settings.quick},
        "strategies": list(STRATEGIES),
        "key_figures": [
            {"figure": k.figure, "target": k.target, "values": k.values, "met": k.met} for k in keys
        ],
        "sections": {s.name: s.data for s in sections},
    }
    json_path.write_text(
        json.dumps(clean(payload), indent=1, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    figures = tuple(p for s in sections for p in s.figures)
    return Report(
        name, md_path, json_path, figures, tuple(sections), tuple(keys), runner.runs,
        runner.cpu_s, wall,
    )  # fmt: skip


def _markdown(
    name: str,
    sections: list[Section],
    keys: list[KeyFigure],
    settings: Settings,
    runner: Runner,
    wall_s: float,
    command: str | None,
) -> str:
    from drone.strategies import STRATEGIES as REGISTRY

    try:
        version = metadata.version("rangecover")
    except metadata.PackageNotFoundError:
        version = "unknown"
    version += f", {_revision()}"
    lines = [
        f"# rangecover experiments: {name}",
        "",
        f"- command: `{command or _command(name, settings, runner)}`",
        f"- wall time: {wall_s:.0f} s on {runner.workers} worker process(es); {runner.runs} runs"
        f" computed in {runner.cpu_s:.0f} CPU-s (≈ {runner.cpu_s / runner.workers:.0f} s of wall"
        f" time on {runner.workers} free cores); rangecover {version}",
        "- per experiment: " + ", ".join(f"{s.name} {s.wall_s:.0f} s" for s in sections),
        "- strategies: "
        + "; ".join(f"`{s}` — {REGISTRY[s].summary}" for s in STRATEGIES if s in REGISTRY),
    ]
    if settings.quick:
        lines.append("- **quick configuration**: a handful of runs, for a look at the shape only")
    if keys:
        lines += [
            "",
            "## Key figures against the strategy targets",
            "",
            "✓ met, ✗ not met (both strategies measured the same way).",
            "",
            key_markdown(keys, STRATEGIES),
        ]
    for s in sections:
        lines += ["", f"## {s.title}", "", f"_(`{s.name}`, {s.wall_s:.0f} s)_", "", s.markdown]
    return "\n".join(lines) + "\n"


def _revision() -> str:
    """The source tree the runs came from: commit, and whether the code differed from it."""
    root = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str:
        done = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
        )
        return done.stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", "*.py")
    except (OSError, subprocess.SubprocessError):
        return "source revision unknown"
    return f"commit {head}" + (" with uncommitted changes to Python files" if dirty else "")


def _command(name: str, settings: Settings, runner: Runner) -> str:
    parts = ["python -m groundstation experiment", name, "--out DIR"]
    if settings.seeds is not None:
        parts.append(f"--seeds {settings.seeds}")
    if runner.scheduler is not None:
        parts.append(f"--scheduler {runner.scheduler}")
    else:
        parts.append(f"--workers {runner.workers}")
    if settings.quick:
        parts.append("--quick")
    return " ".join(parts)


def run_experiment(
    name: str,
    out_dir: Path,
    seeds: int | None = None,
    workers: int | None = None,
    quick: bool = False,
    progress: bool = True,
    scheduler: str | None = None,
) -> int:
    """The ``experiment`` subcommand; :class:`ExperimentError` (bad input) goes to the CLI."""
    if name not in NAMES:
        raise UnknownExperimentError(name)
    settings = Settings(seeds=seeds, quick=quick)
    with Runner(workers, progress=progress, scheduler=scheduler) as runner:
        command = _command(name, settings, runner).replace("DIR", str(out_dir))
        report = make_report(name, out_dir, settings, runner, command)
    print(
        f"{report.markdown}: {len(report.sections)} experiment(s), {len(report.figures)}"
        f" figure(s), {report.runs} runs ({report.cpu_s:.0f} CPU-s), {report.wall_s:.0f} s"
        f" on {runner.workers} worker(s)"
    )
    for k in report.key_figures:
        values = "; ".join(f"{s} {v}" for s, v in k.values.items())
        print(f"  {k.figure}: {values} (target {k.target})")
    return 0
