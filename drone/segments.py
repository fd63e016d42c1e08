"""The drone's path cut into segments of travel, and the shadowing field's kernel
between them (:mod:`drone.static_fit` pools each beacon's readings per segment).

A segment is ``length_m`` of 3D travel; its centre is the mean of the drone positions of
the readings in it. When the path grows past ``most`` segments, neighbours are merged
and the segment length doubles (the caller halves the segment number it stored with
each reading: :meth:`PathSegments.add` says when).
"""

from __future__ import annotations

import numpy as np


class PathSegments:
    def __init__(self, length_m: float, most: int) -> None:
        self.length_m = length_m
        self.most = most
        self.travel_m = 0.0
        """Path travelled so far (m, 3D)."""
        self._last: np.ndarray | None = None
        self._sums = np.zeros((0, 4))
        """Per segment: Σx, Σy, Σz, count of the readings' drone positions."""

    def __len__(self) -> int:
        return len(self._sums)

    def add(self, where: np.ndarray) -> tuple[int, bool]:
        """The segment of readings taken at ``where`` (the drone's mean position), and
        whether the segments were merged first."""
        if self._last is not None:
            self.travel_m += float(np.linalg.norm(where - self._last))
        self._last = where
        seg = int(self.travel_m // self.length_m)
        if seg >= len(self._sums):
            grow = np.zeros((seg + 1 - len(self._sums), 4))
            self._sums = np.vstack([self._sums, grow])
        merged = len(self._sums) > self.most
        if merged:
            self._coarsen()
            seg = int(self.travel_m // self.length_m)
        self._sums[seg, 0:3] += where
        self._sums[seg, 3] += 1.0
        return seg, merged

    def _coarsen(self) -> None:
        """Merge neighbouring segments: the segment length doubles."""
        self.length_m *= 2.0
        n = len(self._sums)
        merged = np.zeros(((n + 1) // 2, 4))
        np.add.at(merged, np.arange(n) // 2, self._sums)
        self._sums = merged

    def kernel(self, var_u: float, length: float, along_path: bool = False) -> np.ndarray:
        """(S, S): the field's covariance between the segments, σ_u² e^(−d/L), with d the
        distance between their centres — or, ``along_path``, the travel between them
        (a correlation in time: where the drone comes back over the same ground, a
        field's value is the same and a drift's is not)."""
        if along_path:
            at = np.arange(len(self._sums)) * self.length_m
            d = np.abs(at[:, None] - at[None, :])
        else:
            c = self._sums
            centre = c[:, 0:3] / np.maximum(c[:, 3:4], 1.0)
            d = np.sqrt(((centre[:, None, :] - centre[None, :, :]) ** 2).sum(axis=2))
        return var_u * np.exp(-d / max(length, 1e-9))
