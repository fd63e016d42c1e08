"""The executor seam: the same tasks on a ``dask.distributed`` cluster (a LocalCluster of
two worker processes on loopback) give the numbers of the local pool, report and all."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from distributed import LocalCluster

from groundstation.cli import main
from groundstation.experiments.common import ExperimentError
from groundstation.experiments.executor import Runner
from groundstation.experiments.runs import StaticTask, run_static


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        worker_dashboard_address=None,
    ) as cluster:
        yield str(cluster.scheduler_address)


def _cost(task: StaticTask) -> float:
    return float(task.seed)


def test_a_cluster_gives_the_local_pools_numbers(scheduler: str) -> None:
    tasks = [StaticTask(s, 10, seed, 2.0, 30.0) for s in ("paper", "pursuit") for seed in (1, 2)]
    with Runner(2) as pool:
        local = pool.map(run_static, tasks, "local", _cost)
    with Runner(scheduler=scheduler, progress=False) as remote:
        assert remote.workers == 2
        distributed = remote.map(run_static, tasks, "cluster", _cost)
        assert remote.runs == len(tasks)
    assert distributed == local


def test_the_command_with_a_scheduler_writes_the_same_report(
    scheduler: str, tmp_path: Path
) -> None:
    args = ["experiment", "table3", "--quick", "--seeds", "1"]
    assert main([*args, "--out", str(tmp_path / "pool"), "--workers", "2"]) == 0
    assert main([*args, "--out", str(tmp_path / "dask"), "--scheduler", scheduler]) == 0
    pool = json.loads((tmp_path / "pool" / "table3.json").read_text(encoding="utf-8"))
    dask = json.loads((tmp_path / "dask" / "table3.json").read_text(encoding="utf-8"))
    assert dask == pool
    text = (tmp_path / "dask" / "table3.md").read_text(encoding="utf-8")
    assert f"--scheduler {scheduler}" in text


def test_an_unreachable_scheduler_is_one_error_naming_it() -> None:
    with pytest.raises(ExperimentError, match=r"--scheduler = 'tcp://127.0.0.1:9': cannot"):
        Runner(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0)
