"""drone/heap.py: glibc's malloc told to give back what the drone frees (its effect on
the drone's memory is measured in bench/strangers.py, on its compute in bench/step_time.py,
not here)."""

from __future__ import annotations

import platform

import pytest

from drone.heap import bound_heap

pytestmark = pytest.mark.pure


def test_the_heap_is_bounded_where_glibc_runs_the_drone_and_left_alone_elsewhere() -> None:
    assert bound_heap() is (platform.libc_ver()[0] == "glibc")
