"""The drone's recent path, so that a reading that arrives late is placed where the drone
was when it was taken (by the tracker) and ranged at the altitude it was taken at (by the
core).

Each reading is tagged with the drone's position at its stamp. Over a healthy link it
arrives within the control step it was taken in, and the tracker interpolates between
that step's two poses. Through a stalled link it arrives seconds late (behind a relay
that gave up a dead session the drone heard no RSSI for 5.3 s of mission time, in the
multi-host tests), and placed at the drone's pose on arrival it would be off by the
distance flown since (up to 0.5 m/s × 5.3 s ≈ 2.7 m). Noise-free readings of 3 s that
arrive in one step leave the fits 0.35 m off when placed so; placed from the trail, they
are exact (test_tracking).
"""

from __future__ import annotations

import numpy as np

TRAIL_S = 30.0
"""How far back the trail holds the drone's path (mission s). The core drops a reading
stamped earlier than this before its newest step (``rssi/late``): nothing would place it."""


class PoseTrail:
    """The drone's (t, x, y, z) at each control step over the last ``span_s``."""

    def __init__(self, span_s: float = TRAIL_S, capacity: int = 512) -> None:
        self.span_s = span_s
        self._t = np.empty(capacity)
        self._xyz = np.empty((capacity, 3))
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def newest(self) -> tuple[np.ndarray, float] | None:
        """The newest step's position and time, if any."""
        n = self._n
        return (self._xyz[n - 1].copy(), float(self._t[n - 1])) if n else None

    def append(self, t_s: float, xyz: np.ndarray | tuple[float, float, float]) -> None:
        """The drone at ``xyz`` at ``t_s``; a time not after the newest replaces it."""
        n = self._n
        if n and t_s <= self._t[n - 1]:
            self._xyz[n - 1] = xyz
            return
        if n == len(self._t):
            keep = int(np.searchsorted(self._t[:n], t_s - self.span_s))
            if keep == 0:
                self._grow()
            else:
                self._t[: n - keep] = self._t[keep:n]
                self._xyz[: n - keep] = self._xyz[keep:n]
                n -= keep
        self._t[n] = t_s
        self._xyz[n] = xyz
        self._n = n + 1

    def _grow(self) -> None:
        size = 2 * len(self._t)
        t, xyz = np.empty(size), np.empty((size, 3))
        t[: self._n], xyz[: self._n] = self._t[: self._n], self._xyz[: self._n]
        self._t, self._xyz = t, xyz

    def altitude_at(self, t_s: float) -> float | None:
        """The drone's altitude at ``t_s``; None if that is more than ``span_s`` before the
        newest step (or the trail is empty): nothing would place a reading of then."""
        n = self._n
        if not n or t_s < self._t[n - 1] - self.span_s:
            return None
        return float(np.interp(t_s, self._t[:n], self._xyz[:n, 2]))

    def place(self, stamps: np.ndarray, now: np.ndarray, t_s: float) -> np.ndarray:
        """Where the drone was at each of ``stamps`` (shape (k, 3)), given that it is at
        ``now`` at ``t_s``, a step newer than the trail: linear between the newest step
        and now (a stamp after ``t_s`` is placed at now), from the trail before it."""
        last = self.newest()
        if last is None or t_s <= last[1]:
            return np.broadcast_to(now, (len(stamps), 3))
        before, t_before = last
        share = np.clip((stamps - t_before) / (t_s - t_before), 0.0, 1.0)
        where = before[None, :] + share[:, None] * (now - before)[None, :]
        late = stamps < t_before
        if late.any():
            # Taken before the newest step (a stalled link): where the drone was then.
            where[late] = self.at(stamps[late])
        return where

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """The drone's position at each of ``t_s`` (shape (k, 3)), linear between the
        steps around it; before the oldest step, the oldest position (and after the
        newest, the newest). The trail must not be empty."""
        n = self._n
        assert n, "an empty trail places nothing"
        t = self._t[:n]
        return np.column_stack([np.interp(t_s, t, self._xyz[:n, k]) for k in range(3)])
