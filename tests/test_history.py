"""What a full reading history keeps (drone/history.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drone.history import thin
from drone.static_fit import StaticFit
from drone.static_fit_config import StaticFitConfig
from shared.radio import RadioModel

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


@pytest.mark.parametrize("walked", [False, True])
def test_a_full_static_history_forgets_its_highest_readings_first(walked: bool) -> None:
    """A drone that read a target low and then hovers at 30 m: a group never seen
    walking keeps its low readings (they place the target; from 30 m the RSSI barely
    changes along the ground), one that walked slides past them (it may walk on)."""
    model = RadioModel()
    fit = StaticFit(model, StaticFitConfig(history_max=64, merge_max=1), walked=walked)
    slot = np.array([0])
    t = 0.0

    def read(x: float, y: float, z: float) -> None:
        rssi = float(model.mean_rssi(np.array((x - 3.0) ** 2 + (y - 4.0) ** 2 + z * z)))
        fit.append(slot, np.array([[t, x, y, z, rssi]]))

    for i in range(40):  # an arc at 5 m past the target at (3, 4)
        t += 0.1
        read(6.0 * math.cos(i / 10.0), 6.0 * math.sin(i / 10.0), 5.0)
    for _ in range(400):  # then the hover at 30 m, far more than the history holds
        t += 0.1
        read(4.0, 4.0, 30.0)
    z = fit._window(slot)[2][0]  # the history's altitudes (private: no public view)
    kept = z[fit._window(slot)[4][0] > 0]
    assert len(kept) < 440  # the history is full: it forgot
    low = int(np.isclose(kept, 5.0).sum())
    assert low == (0 if walked else 40)
