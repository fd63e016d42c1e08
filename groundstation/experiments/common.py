"""What every experiment shares: the interface, settings, errors, Markdown helpers.

An experiment is one module with three pure steps, bound together by :class:`Experiment`:
``plan(settings)`` says which runs to make (a frozen plan, from the command line's
:class:`Settings`), ``compute(plan, runner)`` makes them on a
:class:`~groundstation.experiments.executor.Runner` and returns the data, and
``render(data, figures)`` writes the figures and returns the report's :class:`Section`.
Percentiles are :func:`shared.stats.percentile` (linear interpolation, numpy's default).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

from shared.errors import RangecoverError
from shared.stats import percentile

if TYPE_CHECKING:
    from groundstation.experiments.executor import Runner

P = TypeVar("P")
D = TypeVar("D")


class ExperimentError(RangecoverError):
    """A bad experiment request: unknown name, bad option value, missing input file."""

    def __init__(self, what: str, value: object, rule: str) -> None:
        self.what = what
        self.value = value
        self.rule = rule
        super().__init__(f"experiment: {what} = {value!r}: {rule}")


@dataclass(frozen=True)
class Settings:
    """The command line's choices, shared by every experiment."""

    seeds: int | None = None
    """Seeds (random groups or noise draws) per configuration; None: each one's default."""
    quick: bool = False
    """A tiny configuration (tests, a look at the report's shape)."""

    def count(self, default: int, quick: int) -> int:
        if self.seeds is not None:
            return self.seeds
        return quick if self.quick else default


@dataclass(frozen=True)
class Section:
    """One experiment's part of the report."""

    name: str
    title: str
    markdown: str
    figures: tuple[Path, ...]
    data: dict[str, Any]
    """The numbers behind the section (deterministic: no timings), for NAME.json."""
    wall_s: float = 0.0


# --- numbers and Markdown -------------------------------------------------------------


class _Task(Protocol):
    @property
    def strategy(self) -> str: ...
    @property
    def m(self) -> int: ...


class _Outcome(Protocol):
    @property
    def task(self) -> _Task: ...


OutcomeT = TypeVar("OutcomeT", bound=_Outcome)


def select(
    outcomes: Iterable[OutcomeT], strategy: str, m: int | None = None, **task: object
) -> list[OutcomeT]:
    """The outcomes of ``strategy`` (with ``m`` targets, any when None) whose task holds
    the values of ``task`` (``sigma_db=2.0``)."""
    return [
        o
        for o in outcomes
        if o.task.strategy == strategy
        and (m is None or o.task.m == m)
        and all(getattr(o.task, k) == v for k, v in task.items())
    ]


def median(values: Sequence[float]) -> float:
    return percentile(values, 50.0)


def mean(values: Sequence[float]) -> float:
    data = [v for v in values if not math.isnan(v)]
    return math.fsum(data) / len(data) if data else math.nan


def num(value: float | None, digits: int = 3, unit: str = "") -> str:
    """A number for a table; ``–`` for none or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}{unit}"


def pct(value: float | None) -> str:
    return num(None if value is None else 100.0 * value, 0, " %")


def xy(point: Sequence[float]) -> str:
    """A 2D point for a table: ``(x, y)`` with 2 decimals."""
    return f"({float(point[0]):.2f}, {float(point[1]):.2f})"


def md_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def clean(value: Any) -> Any:
    """JSON-ready: floats rounded to 9 decimals, NaN as None, tuples as lists."""
    if isinstance(value, float):
        return None if not math.isfinite(value) else round(value, 9) + 0.0
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    return value


@dataclass
class Figures:
    """Figure files of a section, in the order they are made."""

    out_dir: Path
    paths: list[Path] = field(default_factory=list)

    def path(self, name: str) -> Path:
        path = self.out_dir / f"{name}.png"
        self.paths.append(path)
        return path

    def markdown(self) -> str:
        return "\n\n".join(f"![{p.stem}]({p.name})" for p in self.paths)


@dataclass(frozen=True)
class Experiment(Generic[P, D]):
    """One experiment: its name, title and its three steps (see the module doc)."""

    name: str
    plan: Callable[[Settings], P]
    compute: Callable[[P, Runner], D]
    render: Callable[[D, Figures], Section]

    def run(self, settings: Settings, runner: Runner, figures: Figures) -> tuple[Section, D]:
        data = self.compute(self.plan(settings), runner)
        return self.render(data, figures), data
