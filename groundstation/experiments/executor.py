"""Where the experiments' tasks run: :class:`Runner`, the one executor seam.

:class:`Runner` maps a measurement over its tasks with a progress bar on stderr. Each
task is a frozen dataclass and each measurement a pure function of it (every random draw
is seeded from the task), so the results do not depend on where or in which order the
tasks run; the runner returns them in the order of the tasks. The work goes to

- this process (``workers == 1``),
- a local pool of ``workers`` processes (the default; forkserver: no fork of a process
  that may hold threads), or
- with ``scheduler = ADDRESS``, an existing ``dask.distributed`` cluster (its workers must
  import this package, the same version); ``workers`` is then the cluster's thread count.

It also keeps every result of its lifetime by task: an experiment that asks again for a
run another one already made (the noise study's noise-free row and Table 3's runs) gets
it without flying it again.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from drone.heap import bound_heap
from groundstation.experiments.common import ExperimentError
from shared.lifecycle import ClosedOnExit

T = TypeVar("T", bound=Hashable)
R = TypeVar("R")

DEFAULT_WORKERS = 2
CONNECT_TIMEOUT_S = 20.0
"""How long ``--scheduler`` waits for the cluster to answer."""


def default_workers() -> int:
    return max(1, min(DEFAULT_WORKERS, os.cpu_count() or 1))


class Runner(ClosedOnExit):
    """Runs measurements over tasks, in parallel, with a progress bar; use as a context."""

    def __init__(
        self,
        workers: int | None = None,
        progress: bool = True,
        scheduler: str | None = None,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
    ) -> None:
        workers = default_workers() if workers is None else workers
        if workers < 1:
            raise ExperimentError("--workers", workers, "must be >= 1")
        self.workers = workers
        self.progress = progress
        self.scheduler = scheduler
        self._client: Any = None
        self._pool: Executor | None = None
        if scheduler is not None:
            self._pool = self._connect(scheduler, connect_timeout_s)
        self._cache: dict[tuple[str, Hashable], Any] = {}
        self.runs = 0
        """Measurements actually made (not served from the cache)."""
        self.cpu_s = 0.0
        """CPU time of those measurements, summed over the workers (s)."""

    def _connect(self, address: str, timeout_s: float) -> Executor:
        from distributed import Client

        try:
            self._client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ExperimentError("--scheduler", address, f"cannot be reached: {exc}") from None
        self.workers = max(1, sum(self._client.nthreads().values()))
        executor: Executor = self._client.get_executor(pure=False)
        return executor

    def close(self) -> None:
        if self._client is not None:
            self._client.close()  # its executor has no cancel_futures; closing cancels
            self._client = None
        elif self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool = None

    def _executor(self) -> Executor:
        if self._pool is None:
            context = multiprocessing.get_context("forkserver")
            # Each worker's heap as the drone process's (its missions run the drone core).
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=context, initializer=bound_heap
            )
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
            local = self.scheduler is None and (self.workers == 1 or len(todo) <= 1)
            if local:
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
