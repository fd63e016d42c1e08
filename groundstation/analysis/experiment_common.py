"""What every experiment shares: settings, errors, the parallel runner, Markdown helpers.

:class:`Runner` maps a measurement over its tasks on a pool of worker processes with a
progress bar on stderr. Each task is a frozen dataclass and each measurement a pure
function of it (every random draw is seeded from the task), so the results do not depend
on the number of workers or on the order the pool finishes them in; the runner returns
them in the order of the tasks. It also keeps every result of the process's lifetime by
task: an experiment that asks again for a run another one already made (the noise study's
noise-free row and Table 3's runs) gets it without flying it again.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

from shared.errors import RangecoverError

T = TypeVar("T", bound=Hashable)
R = TypeVar("R")

DEFAULT_WORKERS = 2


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


def default_workers() -> int:
    return max(1, min(DEFAULT_WORKERS, os.cpu_count() or 1))


class Runner:
    """Runs measurements over tasks, in parallel, with a progress bar; use as a context.

    ``workers == 1`` runs in this process. The pool (forkserver: no fork of a process
    that may hold threads) starts on the first task that needs it.
    """

    def __init__(self, workers: int | None = None, progress: bool = True) -> None:
        workers = default_workers() if workers is None else workers
        if workers < 1:
            raise ExperimentError("--workers", workers, "must be >= 1")
        self.workers = workers
        self.progress = progress
        self._pool: ProcessPoolExecutor | None = None
        self._cache: dict[tuple[str, Hashable], Any] = {}
        self.runs = 0
        """Measurements actually made (not served from the cache)."""
        self.cpu_s = 0.0
        """CPU time of those measurements, summed over the workers (s)."""

    def __enter__(self) -> Runner:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            context = multiprocessing.get_context("forkserver")
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
        return self._pool

    def _keep(self, name: str, task: Hashable, timed: tuple[Any, float]) -> None:
        self._cache[(name, task)] = timed[0]
        self.runs += 1
        self.cpu_s += timed[1]

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        desc: str,
        cost: Callable[[T], float] | None = None,
    ) -> list[R]:
        """``[fn(t) for t in tasks]``, in parallel; ``cost`` orders the work longest first."""
        name = f"{fn.__module__}.{fn.__qualname__}"
        todo = list(dict.fromkeys(t for t in tasks if (name, t) not in self._cache))
        if cost is not None:
            todo.sort(key=lambda t: -cost(t))
        from tqdm import tqdm

        bar = tqdm(
            total=len(tasks),
            initial=len(tasks) - len(todo),
            desc=desc,
            file=sys.stderr,
            disable=not self.progress,
            dynamic_ncols=True,
            mininterval=0.5,
        )
        try:
            if self.workers == 1 or len(todo) <= 1:
                for task in todo:
                    self._keep(name, task, _timed(fn, task))
                    bar.update(1)
            else:
                pool = self._executor()
                futures: dict[Future[tuple[R, float]], T] = {
                    pool.submit(_timed, fn, t): t for t in todo
                }
                for future in as_completed(futures):
                    self._keep(name, futures[future], future.result())
                    bar.update(1)
            bar.update(len(tasks) - bar.n)
        finally:
            bar.close()
        return [self._cache[(name, t)] for t in tasks]


def _timed(fn: Callable[[T], R], task: T) -> tuple[R, float]:
    start = time.process_time()
    result = fn(task)
    return result, time.process_time() - start


# --- numbers and Markdown -------------------------------------------------------------


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (linear interpolation, like numpy's default); NaN if empty."""
    data = sorted(v for v in values if not math.isnan(v))
    if not data:
        return math.nan
    pos = (len(data) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    return data[lo] + (data[hi] - data[lo]) * (pos - lo)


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
