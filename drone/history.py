"""Bounded per-beacon reading histories, shared by the fits of :mod:`drone.static_fit`
and :mod:`drone.motion_fit`.

A history is an array ``data`` of shape (rows, slots, H): one column per reading of a
slot, ``n[slot]`` columns in use. One row holds the weight (how many readings a column
stands for); the rows before it are values averaged when columns merge; an optional
``key`` row (a path segment) must agree for two columns to merge and is kept as it is.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class SlotHistories(ABC):
    """Per-slot histories and per-slot state arrays that grow together."""

    _cap: int
    _hist: int
    _data: np.ndarray
    _n: np.ndarray

    @abstractmethod
    def _alloc(self, capacity: int, history: int) -> None:
        """Fresh arrays for ``capacity`` slots of ``history`` columns."""

    @abstractmethod
    def _state(self) -> tuple[np.ndarray, ...]:
        """The per-slot state arrays (first axis: the slot)."""

    @abstractmethod
    def _thin(self, slot: int) -> None:
        """Make room in the full history of ``slot``."""

    def _make_room(self, slots: np.ndarray, history_max: int) -> None:
        """Before appending one column to each of ``slots``: grow the histories up to
        ``history_max`` columns, then thin the full ones."""
        full = slots[self._n[slots] >= self._hist]
        if len(full):
            if self._hist < history_max:
                self._resize(self._cap, min(2 * self._hist, history_max))
            else:
                for s in full:
                    self._thin(int(s))

    def ensure(self, capacity: int) -> None:
        """Room for slots ``0 … capacity − 1``."""
        if capacity > self._cap:
            self._resize(max(capacity, 2 * self._cap), self._hist)

    def _resize(self, capacity: int, history: int) -> None:
        data, old = self._data, self._state()
        c, h = self._cap, self._hist
        self._alloc(capacity, history)
        self._data[:, :c, :h] = data
        for a, b in zip(old, self._state(), strict=True):
            b[:c] = a


def window(
    data: np.ndarray, n: np.ndarray, slots: np.ndarray, weight: int, stride: int = 1
) -> np.ndarray:
    """The (rows, k, H) histories of ``slots``, weights zero past each one's count; with
    ``stride``, every stride-th reading (the latest kept), weighted stride times. In C
    order, as the sums of :mod:`drone.kernels` read them (numpy's fancy-indexed gathers
    are not, and the sums would copy them first)."""
    counts = n[slots]
    h = int(counts.max()) if len(slots) else 0
    if stride <= 1:
        out = np.take(data[:, :, :h], slots, axis=1)
        out[weight] = np.where(np.arange(h)[None, :] < counts[:, None], out[weight], 0.0)
        return out
    cols = (counts[:, None] - 1) - stride * np.arange((h + stride - 1) // stride)[None, :]
    ok = cols >= 0
    # By flat index: C order without a strided gather's copy (3x faster).
    flat = slots[:, None] * data.shape[2] + np.maximum(cols, 0)
    out = np.take(data.reshape(data.shape[0], -1), flat, axis=1)
    out[weight] = np.where(ok, out[weight] * stride, 0.0)
    return out


def thin(
    rows: np.ndarray,
    n: int,
    weight: int,
    merge_max: int,
    key: int | None = None,
    worth: np.ndarray | None = None,
) -> int:
    """Make room in one full history ``rows`` (rows, H) of ``n`` columns; the new count.

    Consecutive pairs of the older half merge when their weights sum to at most
    ``merge_max`` (and their ``key`` agrees): weighted means of the value rows, weights
    summed. Readings a period apart were taken centimetres apart, so a merge keeps
    nearly all their information, where dropping one would lose half of it. Once the
    older half is merged as far as that goes, a quarter of the columns is forgotten: the
    oldest (the history then slides), or with ``worth`` ((n,), what each column is worth
    to the fit) the least worth, the others kept in their order."""
    pairs = (n // 2) // 2
    w = rows[weight, : 2 * pairs]
    can = (w[0::2] + w[1::2]) <= merge_max
    if key is not None:
        k = rows[key, : 2 * pairs]
        can &= k[0::2] == k[1::2]
    if can.sum() < max(n // 16, 1):
        drop = n // 4
        if worth is None:
            rows[:, : n - drop] = rows[:, drop:n].copy()
        else:
            kept = np.sort(np.argsort(worth[:n], kind="stable")[drop:])
            rows[:, : n - drop] = rows[:, kept]
        return n - drop
    count = rows.shape[0]
    old = rows[:, : 2 * pairs].reshape(count, pairs, 2)
    total = old[weight].sum(axis=1)
    merged = old[:, :, 0].copy()
    merged[:weight] = (old[:weight] * old[weight]).sum(axis=2) / total
    merged[weight] = total
    keep = np.empty((count, pairs, 2))
    keep[:, :, 0] = np.where(can, merged, old[:, :, 0])
    keep[:, :, 1] = old[:, :, 1]
    alive = np.stack([np.ones(pairs, dtype=bool), ~can], axis=1).reshape(-1)
    head = keep.reshape(count, -1)[:, alive]
    rest = rows[:, 2 * pairs : n].copy()
    m = head.shape[1]
    rows[:, :m] = head
    rows[:, m : m + rest.shape[1]] = rest
    return m + rest.shape[1]
