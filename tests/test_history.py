"""What a full reading history keeps (drone/history.py)."""

from __future__ import annotations

import numpy as np
import pytest

from drone.history import thin

pytestmark = pytest.mark.pure


def _full(n: int) -> np.ndarray:
    """Rows value, weight, key of ``n`` columns that cannot merge (each its own key)."""
    rows = np.zeros((3, n))
    rows[0] = np.arange(n, dtype=float)
    rows[1] = 4.0
    rows[2] = np.arange(n, dtype=float)
    return rows


def test_without_worth_a_full_history_forgets_its_oldest_quarter() -> None:
    rows = _full(64)
    n = thin(rows, 64, weight=1, merge_max=4, key=2)
    assert n == 48
    np.testing.assert_array_equal(rows[0, :n], np.arange(16, 64))


def test_with_worth_it_forgets_the_least_worth_and_keeps_the_rest_in_order() -> None:
    rows = _full(64)
    rng = np.random.default_rng(3)
    worth = rng.uniform(0.0, 1.0, 64)
    n = thin(rows, 64, weight=1, merge_max=4, key=2, worth=worth)
    assert n == 48
    kept = rows[0, :n].astype(int)
    assert (np.diff(kept) > 0).all()  # the order of the readings stays
    assert set(kept) == set(np.argsort(worth)[16:])
    assert worth[kept].min() >= np.sort(worth)[15]


def test_columns_that_can_merge_merge_before_any_is_forgotten() -> None:
    rows = _full(64)
    rows[1] = 1.0
    rows[2] = 0.0  # one key: pairs of the older half merge
    worth = np.zeros(64)
    n = thin(rows, 64, weight=1, merge_max=4, key=2, worth=worth)
    assert n == 48
    assert rows[1, :n].sum() == 64.0  # every reading still counted
