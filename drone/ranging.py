"""Per-beacon range filtering: RSSI → 2D range d and range rate ḋ.

Each sample is inverted to a 3D range with the radio model (eq. 4 inverted, its
log-normal bias handled as in :mod:`shared.radio`: the mean-unbiased D̂·e^(−s²/2)),
projected to the 2D range at the drone's known altitude (eq. 5), and fed to a
constant-velocity Kalman filter whose state is [d, ḋ]. The law (6) needs ḋ, and
differentiating a noisy range is useless; the filter gives both, predicted to any later
control time.

Noise: the measurement noise comes from the shadowing σ (dB): a log-normal range has a
relative spread σ·ln10/(10ε), which eq. (5) stretches by D/d; a small floor keeps the
noise-free case well posed. The process noise is a white acceleration of the range of
about v̄·ū (the fastest the range rate of a turning robot changes), so that noise-free
tracking lags little.

**One filter per beacon, batched.** The equations are filterpy's ``KalmanFilter``
(``predict`` with F = [[1, dt], [0, 1]] and Q = q·[[dt⁴/4, dt³/2], [dt³/2, dt²]];
``update`` with H = [1, 0] and the Joseph form P = (I − KH) P (I − KH)ᵀ + K R Kᵀ),
written out element by element for this F and H (P stays symmetric, the Joseph form
reduces to three products) over arrays with one row per beacon, so one control
step updates every filter with a few dozen numpy operations whatever the group's size
(``tests/test_ranging.py`` checks the batch against filterpy itself, sample for
sample). Why not one filterpy filter per beacon: a filterpy ``update`` + ``predict`` of
a 2-state filter costs ~33 µs (dot products of tiny arrays, copies, checks), so 1000
beacons at 10 Hz cost ~33 ms a step — measured by ``python -m bench step`` before this
change: 44 ms a step at m = 1000, 2.6 ms at m = 60 (figures in bench/step_time.py).

Samples are queued by :meth:`RangeBank.observe` (which still answers at once whether a
sample is dropped) and folded in at the next :meth:`RangeBank.ranges`, in the order they
arrived. Bad samples never raise: ``observe`` returns the reason a sample was dropped
(``rssi/stale``, ``rssi/range``, ``beacon/overflow``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple, overload

import numpy as np

from shared.radio import MAX_DISTANCE_M, RSSI_MAX_DBM, RSSI_MIN_DBM, RadioError, RadioModel
from shared.scenario import DroneConfig

_MIN_GROUND_RANGE_M = 0.5
"""Below this 2D range the D/d stretch of the noise is capped (it diverges at d = 0)."""


class Range(NamedTuple):
    """A beacon's filtered 2D range (m), range rate (m/s) and the variance of d (m²)."""

    d: float
    rate: float
    var: float


@dataclass(frozen=True)
class RangeFilterConfig:
    """The filter's own parameters; the radio's (σ, ε) come from the model it is given."""

    floor_m: float = 0.001
    """Standard deviation floor of a 2D range measurement (m)."""
    accel_sigma: float = 0.5
    """Standard deviation of the range's white acceleration (m/s²)."""
    rate_sigma0: float = 1.0
    """Initial standard deviation of ḋ (m/s)."""

    @classmethod
    def for_drone(cls, drone: DroneConfig) -> RangeFilterConfig:
        return cls(accel_sigma=drone.v_max * drone.u_max, rate_sigma0=2.0 * drone.v_max)

    def variance(self, model: RadioModel, distance_3d: float, ground: float) -> float:
        """Variance of the 2D range measured as ``ground`` from a 3D range under
        ``model`` (its relative spread σ·ln10/(10ε))."""
        stretch = distance_3d / max(ground, _MIN_GROUND_RANGE_M)
        sigma = model.log_sigma * distance_3d * stretch
        return sigma * sigma + self.floor_m * self.floor_m


class RangeTable(Mapping[str, Range]):
    """Every beacon's range at one time: a read-only mapping in the order first heard,
    backed by arrays (``ids``, ``d``, ``rate``, ``var``) so that a consumer that wants
    them all at once need not build one :class:`Range` per beacon."""

    def __init__(
        self,
        ids: tuple[str, ...],
        index: Mapping[str, int],
        d: np.ndarray,
        rate: np.ndarray,
        var: np.ndarray,
    ) -> None:
        self.ids, self._index = ids, index
        self.d, self.rate, self.var = d, rate, var
        self._order: np.ndarray | None = None

    def __getitem__(self, beacon: str) -> Range:
        i = self._index[beacon]
        return Range(float(self.d[i]), float(self.rate[i]), float(self.var[i]))

    def __iter__(self) -> Iterator[str]:
        return iter(self.ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __contains__(self, beacon: object) -> bool:
        return beacon in self._index

    def position(self, beacon: str) -> int | None:
        """The row of ``beacon`` in the arrays, or None."""
        return self._index.get(beacon)

    def order(self) -> np.ndarray:
        """Rows farthest first; equal ranges by id (so never by arrival)."""
        if self._order is None:
            if len(self.ids) and len(np.unique(self.d)) < len(self.ids):
                rank = np.argsort(np.argsort(np.array(self.ids)))
                self._order = np.lexsort((rank, -self.d))
            else:
                self._order = np.argsort(-self.d, kind="stable")
        return self._order

    def farthest_row(self) -> int | None:
        """Row of the farthest beacon (equal ranges: the smallest id), or None."""
        if not self.ids:
            return None
        if self._order is not None:
            return int(self._order[0])
        i = int(np.argmax(self.d))
        ties = np.flatnonzero(self.d == self.d[i])
        if len(ties) > 1:
            i = int(min(ties, key=lambda k: self.ids[k]))
        return i

    def farthest(self) -> str | None:
        i = self.farthest_row()
        return None if i is None else self.ids[i]

    def sorted(self) -> SortedRanges:
        return SortedRanges(self)


class SortedRanges(Sequence[tuple[str, Range]]):
    """``(beacon, Range)`` farthest first, built on demand from a :class:`RangeTable`."""

    def __init__(self, table: RangeTable) -> None:
        self.table = table

    def __len__(self) -> int:
        return len(self.table)

    @overload
    def __getitem__(self, i: int) -> tuple[str, Range]: ...

    @overload
    def __getitem__(self, i: slice) -> list[tuple[str, Range]]: ...

    def __getitem__(self, i: int | slice) -> tuple[str, Range] | list[tuple[str, Range]]:
        order = self.table.order()
        if isinstance(i, slice):
            return [self._item(int(k)) for k in order[i]]
        return self._item(int(order[i]))

    def _item(self, k: int) -> tuple[str, Range]:
        t = self.table
        return (t.ids[k], Range(float(t.d[k]), float(t.rate[k]), float(t.var[k])))


def rounds(slots: np.ndarray) -> list[np.ndarray | None]:
    """Split rows by occurrence: round k holds each slot's (k+1)-th row, in order, so a
    round touches each slot once (fancy-indexed updates are unsafe with repeats).
    ``[None]`` means a single round of every row (the common case: no repeats)."""
    n = len(slots)
    if n < 2:
        return [None] if n else []
    order = np.argsort(slots, kind="stable")
    ordered = slots[order]
    first = np.ones(n, dtype=bool)
    first[1:] = ordered[1:] != ordered[:-1]
    if first.all():
        return [None]
    start = np.maximum.accumulate(np.where(first, np.arange(n), 0))
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n) - start
    return [np.flatnonzero(rank == r) for r in range(int(rank.max()) + 1)]


def without_slot(rows: list[float], width: int, slot: int) -> list[float]:
    """A flat queue of ``width``-value records (slot first) without ``slot``'s records."""
    return [v for i in range(0, len(rows), width) if rows[i] != slot
            for v in rows[i : i + width]]  # fmt: skip


class RangeBank:
    """One Kalman filter of (d, ḋ) per beacon heard, at most ``max_beacons``, batched."""

    def __init__(self, model: RadioModel, config: RangeFilterConfig, max_beacons: int) -> None:
        self._model = model
        self._config = config
        self.max_beacons = max_beacons
        self._slots: dict[str, int] = {}
        self._free: list[int] = []
        self._last: list[float] = []
        """Per slot: time of the newest sample accepted (queued or folded)."""
        self._pending: list[float] = []
        """Queued samples, flat: slot, time, RSSI, altitude, slot, …"""
        self._mark: list[int] = []
        """Per slot: the flush round of its newest queued sample (to spot repeats)."""
        self._round = 0
        self._repeats = False
        self._eps10 = 10.0 * model.path_loss_exponent
        self._bias = model.mean_bias_factor
        # A reading whose mean-unbiased range is beyond MAX_DISTANCE_M is out of range
        # (shared.radio raises for it): below this RSSI, with a hair of slack for the
        # rounding at the boundary (those few go through the model itself).
        self._rssi_far = model.tx_power_dbm - self._eps10 * math.log10(MAX_DISTANCE_M * self._bias)
        self._rssi_near = max(self._rssi_far + 1e-9, RSSI_MIN_DBM)
        """Above this (and up to RSSI_MAX_DBM) a reading is plainly in range."""
        self._q = config.accel_sigma**2
        # D̂² / bias² = exp(c·rssi + c0), with c = −2 ln10 / (10ε)
        self._c = -2.0 * math.log(10.0) / self._eps10
        self._c0 = -self._c * model.tx_power_dbm - 2.0 * math.log(self._bias)
        self._floor2 = config.floor_m**2
        self._rel = model.log_sigma
        self._ids: tuple[str, ...] | None = None
        self._index: dict[str, int] = {}
        self._rows = np.zeros(0, dtype=np.int64)
        self._alloc(16)

    def _alloc(self, capacity: int) -> None:
        self._cap = capacity
        self._s = np.zeros((6, capacity))
        """Rows d, ḋ, P00, P01 (= P10), P11, time of the last folded sample."""

    def _grow(self) -> None:
        old, n = self._s, self._cap
        self._alloc(2 * n)
        self._s[:, :n] = old

    def observe(self, beacon: str, rssi_dbm: float, t_s: float, altitude_m: float) -> str | None:
        """Queue one sample taken at ``t_s``; the reason it is dropped, or None."""
        slot = self._slots.get(beacon)
        if slot is None:
            if len(self._slots) >= self.max_beacons:
                return "beacon/overflow"
        elif t_s < self._last[slot]:
            return "rssi/stale"
        if not 0.0 <= altitude_m <= MAX_DISTANCE_M:
            return "rssi/range"
        if not self._rssi_near < rssi_dbm <= RSSI_MAX_DBM and not self._in_range(rssi_dbm):
            return "rssi/range"
        if slot is None:
            slot = self._new_slot(beacon)
        else:
            mark = self._mark
            if mark[slot] == self._round:
                self._repeats = True
            mark[slot] = self._round
        self._last[slot] = t_s
        self._pending.extend((slot, t_s, rssi_dbm, altitude_m))
        return None

    def _in_range(self, rssi_dbm: float) -> bool:
        if not RSSI_MIN_DBM <= rssi_dbm <= RSSI_MAX_DBM:  # also NaN
            return False
        if rssi_dbm > self._rssi_far + 1e-9:
            return True
        if rssi_dbm < self._rssi_far - 1e-9:
            return False
        try:
            return self._model.distance_3d_m(rssi_dbm) <= MAX_DISTANCE_M
        except RadioError:
            return False

    def _new_slot(self, beacon: str) -> int:
        if self._free:
            slot = self._free.pop()
        else:
            slot = len(self._last)
            self._last.append(-math.inf)
            self._mark.append(-1)
            if slot >= self._cap:
                self._grow()
        self._slots[beacon] = slot
        self._s[5, slot] = math.inf  # no sample folded yet: the first one starts the filter
        self._mark[slot] = self._round
        self._ids = None
        return slot

    def forget(self, beacon: str) -> None:
        slot = self._slots.pop(beacon, None)
        if slot is None:
            return
        self._pending = without_slot(self._pending, 4, slot)
        self._last[slot] = -math.inf
        self._free.append(slot)
        self._ids = None

    def __len__(self) -> int:
        return len(self._slots)

    def __contains__(self, beacon: object) -> bool:
        return beacon in self._slots

    def beacons(self) -> Iterator[str]:
        return iter(self._slots)

    # -- the batched filter --------------------------------------------------------

    def _flush(self) -> None:
        rows, self._pending = self._pending, []
        repeats, self._repeats = self._repeats, False
        self._round += 1
        if not rows:
            return
        batch = np.fromiter(rows, np.float64, len(rows)).reshape(-1, 4)
        slot = batch[:, 0].astype(np.int64)
        # A beacon with two samples in one step: fold in rounds, each touching each
        # beacon once, in arrival order.
        with np.errstate(all="ignore"):
            for pick in rounds(slot) if repeats else [None]:
                if pick is None:
                    self._fold(slot, batch)
                else:
                    self._fold(slot[pick], batch[pick])

    def _fold(self, slot: np.ndarray, batch: np.ndarray) -> None:
        t, z = batch[:, 1], batch[:, 3]
        d3_sq = np.exp(self._c * batch[:, 2] + self._c0)
        ground = np.sqrt(np.maximum(d3_sq - z * z, 0.0))
        sigma = self._rel * d3_sq / np.maximum(ground, _MIN_GROUND_RANGE_M)
        r = sigma * sigma + self._floor2
        x0, x1, p00, p01, p11, t_prev = self._s[:, slot]
        new = t_prev == np.inf
        # predict where time advanced: x = F x, P = F P Fᵀ + Q (P is symmetric)
        dt = np.maximum(t - t_prev, 0.0)
        x0 = x0 + x1 * dt
        qdt2 = self._q * dt * dt
        p00 = p00 + dt * (2.0 * p01 + dt * p11 + 0.25 * qdt2 * dt)
        p01 = p01 + dt * (p11 + 0.5 * qdt2)
        p11 = p11 + qdt2
        # update with H = [1, 0]: K = P Hᵀ / (P00 + R); the Joseph form
        # (I − KH) P (I − KH)ᵀ + K R Kᵀ reduces, for this H, to the entries below.
        s = p00 + r
        k0, k1 = p00 / s, p01 / s
        y = ground - x0
        keep = r / s
        out = np.stack([x0 + k0 * y, x1 + k1 * y, p00 * keep, p01 * keep, p11 - k1 * p01, t])
        if new.any():
            # A first sample starts its filter: x = [d, 0], P = diag(R, rate_sigma0²).
            out[:, new] = np.stack(
                [ground[new], 0.0 * r[new], r[new], 0.0 * r[new],
                 np.full(int(new.sum()), self._config.rate_sigma0**2), t[new]]
            )  # fmt: skip
        self._s[:, slot] = out

    def ranges(self, t_s: float) -> RangeTable:
        """Every beacon's range predicted to ``t_s`` (no earlier than its last sample),
        d ≥ 0, in the order first heard."""
        self._flush()
        if self._ids is None:
            self._ids = tuple(self._slots)
            self._rows = np.array([self._slots[b] for b in self._ids], dtype=np.int64)
            self._index = {b: i for i, b in enumerate(self._ids)}
        x0, x1, p00, p01, p11, t = self._s[:, self._rows]
        ahead = np.maximum(t_s - t, 0.0)
        d = np.maximum(x0 + x1 * ahead, 0.0)
        var = p00 + ahead * (2.0 * p01 + ahead * p11)
        return RangeTable(self._ids, self._index, d, x1, var)
