"""Every target's position (and velocity) from its RSSI history: the group tracker.

Pure and vectorised over beacons (one row of each array per beacon), so one control
step costs a few dozen numpy operations whatever the size of the group. The tracker
queues each reading with its time, interpolates the drone's position at that time
between two control steps (from further back for one that arrives late:
:mod:`drone.pose_trail`), and hands (t, x, y, z, rssi) to one of two fits:

- **a static group** — :mod:`drone.static_fit`: per beacon, its position, its p_t
  offset and its ε offset by generalised least squares in the log domain, with a noise
  model of the place (shadowing shared by readings taken close together) and of the
  reading (fading, quantisation), both estimated from the group's residuals;
- **a moving group** — :mod:`drone.motion_fit`: a constant-velocity model per target by
  maximum likelihood in the log domain.

Which of the two: :mod:`drone.motion_state` tests, from the readings alone, whether each
target stands or walks; the group walks when one of its targets does. The declaration
``mobile`` is the initial state only. When the group's state changes, a fresh fit of the
other kind starts from the readings since the change (as the detector dates it), and
until it has placed every target the old fit stands in for the ones it has not (a
handover, no gap in the fixes).

Both take the drone's radio model (:class:`shared.radio.RadioModel`: the nominal p_t,
ε and σ it is told) as an object; neither ever sees a true position.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np

from drone.motion_fit import MotionFit, MotionFitConfig
from drone.motion_state import MotionDetector, MotionStateConfig
from drone.pose_trail import PoseTrail
from drone.ranging import Range, rounds, without_slot
from drone.static_fit import StaticFit
from drone.static_fit_config import StaticFitConfig
from drone.vehicle import Pose
from shared.geometry import Point
from shared.radio import RadioModel

_SMOOTHING = 0.2
"""Weight of a new reading in a beacon's smoothed RSSI (dB)."""


@dataclass(frozen=True)
class TrackerConfig:
    mobile: bool = False
    """The group is declared moving: the detector's initial state (a prior)."""
    detect: bool = True
    """Decide from the readings whether the group moves (False: the declaration holds)."""
    handover_max_s: float = 30.0
    """The old fit stands in for the new one's missing fixes at most this long (s)."""
    position_sd_m: float = 0.0
    """The error of the drone's reported horizontal position (m), which the readings are
    tagged with: reading noise to the motion detector."""
    trust_ratio: float = 0.3
    """A fix is trusted when its standard deviation is below this share of its 3D range."""
    drift_walk_s: float = 8.0
    """A group that stopped walking walks on when the static fit's residuals drift along
    the path; the moving fit then starts from the readings of this many last seconds."""
    stop_readings_share: float = 0.5
    """The static fit after a stop starts from the readings this far into the window
    that showed the stop (0: its start, 1: the detection). That window began before the
    stop, and a fit fed the last of the walk finds a drift of its own making: at 0, a
    group standing from 40 s to the end at 2 dB (stop_and_go's, noise seed 9) was called
    walking on at 81 s; at 1 the fits are slower (hovering converged at 103–124 s →
    117–132 s over 7 noise seeds)."""
    static: StaticFitConfig = field(default_factory=StaticFitConfig)
    motion: MotionFitConfig = field(default_factory=MotionFitConfig)
    motion_state: MotionStateConfig = field(default_factory=MotionStateConfig)


@dataclass(frozen=True)
class Snapshot:
    """Every tracked beacon at one time, as arrays in the order of ``ids``."""

    t_s: float
    ids: tuple[str, ...]
    positions: np.ndarray
    """(m, 2) best estimate now; NaN where there is none yet."""
    velocities: np.ndarray
    """(m, 2) estimated velocity (zero for the static model)."""
    sd: np.ndarray
    """(m,) standard deviation of the position (m): √(trace of its covariance)."""
    trusted: np.ndarray
    """(m,) the estimate is backed by enough geometry and data."""
    placed: np.ndarray
    """(m,) the estimate and its covariance describe where the target may be — with
    the rival basin in ``rivals`` where one is not ruled out — however wide;
    ``trusted``: placed, no rival, and narrow against its range."""
    rivals: np.ndarray
    """(m, 2) a second place the data do not rule out (NaN: none)."""
    ranges: np.ndarray
    """(m,) the 2D range of each beacon (m), from its readings smoothed in dB."""
    ranges3: np.ndarray
    """(m,) the 3D range of each beacon (m), from the same readings (the 2D range is
    √(D² − z²): within a few metres of overhead it is 0 for any D ≤ z, this one is not)."""
    cov: np.ndarray
    """(m, 2, 2) covariance of the position (inf where there is no estimate)."""
    offsets: np.ndarray
    """(m, 2) estimated p_t offset (dB) and its standard deviation (NaN: not estimated)."""
    version: int = 0
    """Changes whenever the positions may have (a cache key for the strategy)."""
    moving: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    """(m,) the detector's state of each target: it walks (empty: not stated)."""

    @cached_property
    def index(self) -> Mapping[str, int]:
        """Row of each id."""
        return {b: i for i, b in enumerate(self.ids)}

    def subset(self, keep: np.ndarray) -> Snapshot:
        """The rows where ``keep`` is true."""
        rows = {
            f.name: getattr(self, f.name)[keep]
            for f in fields(self)
            if f.name not in ("t_s", "ids", "version") and (f.name != "moving" or len(self.moving))
        }
        ids = tuple(b for b, k in zip(self.ids, keep, strict=True) if k)
        return replace(self, ids=ids, **rows)


class GroupTracker:
    """Position estimates of every beacon heard (see the module docstring)."""

    def __init__(self, model: RadioModel, config: TrackerConfig, capacity: int = 16) -> None:
        self.model = model
        self.config = config
        self._slots: dict[str, int] = {}
        self._free: list[int] = []
        self._pending: list[float] = []
        """Queued readings, flat: slot, time, RSSI, slot, …"""
        self._queued: set[int] = set()
        self._repeats = False
        self._trail = PoseTrail()
        self._t = 0.0
        self._version = 0
        self._ids: tuple[str, ...] | None = None
        self._rows = np.zeros(0, dtype=np.int64)
        self._snapshot: Snapshot | None = None
        self._moving: MotionFit | None = None
        self._static: StaticFit | None = None
        self._cap = capacity
        if config.mobile:
            self._moving = MotionFit(
                model, config.motion, capacity, pose_var_m2=config.position_sd_m**2
            )
        else:
            self._static = StaticFit(model, config.static, capacity)
        self._detector = MotionDetector(model, config.motion_state, capacity, config.mobile)
        self._old: MotionFit | StaticFit | None = None
        """The fit being handed over from (see the module docstring)."""
        self._handover_t = -math.inf
        self._range = np.full(capacity, np.nan)
        self._range3 = np.full(capacity, np.nan)
        self._level = np.full(capacity, np.nan)
        """Per beacon, its readings smoothed in dB (the ranges' robust source)."""

    @property
    def moving(self) -> bool:
        """The group's state: some target walks (the declaration until the detector
        decides otherwise)."""
        return self._detector.moving

    @property
    def motion_changes(self) -> int:
        """How often the group's state changed (a strategy resets its plan then)."""
        return self._detector.changes

    def _fits(self) -> list[MotionFit | StaticFit]:
        return [f for f in (self._moving, self._static, self._old) if f is not None]

    def range_log_sd(self) -> float:
        """The standard deviation of ln D̂ for one beacon not yet placed: its readings'
        noise and the p_t offset the static fit's prior still allows."""
        told = self.model.shadowing_sigma_db**2
        if self._static is not None:
            told = max(told, sum(self._static.noise_var)) + self._static.offset_prior_var
        return math.sqrt(told) * math.log(10.0) / (10.0 * self.model.path_loss_exponent)

    @property
    def noise_model_changes(self) -> int:
        """Changes whenever the static fit's noise model changes kind: the spreads
        before and after are not comparable."""
        return 0 if self._static is None else self._static.model_changes

    @property
    def decorrelation_m(self) -> float:
        """The shadowing field's correlation length the static fit found (m); 0 until it
        finds a correlated part in the residuals (or for a mobile group)."""
        if self._static is None or not self._static.field_found:
            return 0.0
        return self._static.length_m

    @property
    def readings_independent(self) -> bool:
        """The static fit's noise model, estimated from at least ``group_min`` trusted
        fits, has never found a correlated field of the place: a reading is as new at one
        place as at another (also under a drift along the path, which is no place's)."""
        fit = self._static
        return fit is not None and not fit.field_seen and fit.noise_fits >= fit.config.group_min

    @property
    def stopped_walking(self) -> bool:
        """The group is static and was followed walking until it stopped."""
        return self._static is not None and self._static.walked

    @property
    def noise_var(self) -> tuple[float, float] | None:
        """The static fit's (per-reading, per-place) noise variances in dB², if static."""
        return None if self._static is None else self._static.noise_var

    # -- storage -------------------------------------------------------------------

    def _slot(self, beacon: str) -> int:
        slot = self._slots.get(beacon)
        if slot is None:
            if self._free:
                slot = self._free.pop()
            else:
                slot = len(self._slots)
                if slot >= self._cap:
                    self._grow()
            self._slots[beacon] = slot
            self._ids = None
        return slot

    def _grow(self) -> None:
        n = self._cap
        self._cap = 2 * n
        for name in ("_range", "_range3", "_level"):
            old = getattr(self, name)
            new = np.full(self._cap, np.nan)
            new[:n] = old
            setattr(self, name, new)
        for fit in self._fits():
            fit.ensure(self._cap)
        self._detector.ensure(self._cap)

    def forget(self, beacon: str) -> None:
        slot = self._slots.pop(beacon, None)
        if slot is None:
            return
        self._pending = without_slot(self._pending, 3, slot)
        self._range[slot] = self._range3[slot] = self._level[slot] = np.nan
        for fit in self._fits():
            fit.clear(slot)
        self._detector.clear(slot)
        self._free.append(slot)
        self._ids = None
        self._snapshot = None

    def __len__(self) -> int:
        return len(self._slots)

    # -- input ---------------------------------------------------------------------

    def observe(self, beacon: str, rssi_dbm: float, t_s: float) -> None:
        """Queue one reading of ``beacon``; it is folded in at the next :meth:`add`,
        with the drone's position at ``t_s`` interpolated between the two steps."""
        slot = self._slots.get(beacon)
        if slot is None:
            slot = self._slot(beacon)
        if slot in self._queued:
            self._repeats = True
        else:
            self._queued.add(slot)
        self._pending.extend((slot, t_s, rssi_dbm))

    def add(self, pose: Pose, ranges: Mapping[str, Range] | None = None, t_s: float = 0.0) -> None:
        """One control step: the drone is at ``pose`` at ``t_s``; fold in the queued
        readings and refresh the estimates. (``ranges`` is unused: this tracker learns
        from the readings themselves.)"""
        now = np.array([pose.x, pose.y, pose.z])
        rows, repeats = self._pending, self._repeats
        self._pending, self._repeats = [], False
        self._queued.clear()
        self._t = t_s
        # Degenerate input (a drone at zero altitude right over a target, a singular
        # matrix) yields inf/NaN that the fits turn into "no fix": not warnings.
        with np.errstate(all="ignore"):
            if rows:
                self._fold_rows(rows, repeats, now, t_s)
            self._trail.append(t_s, now)
            # Solved every step, whoever looks: the fits' course must not depend on
            # when a strategy happens to ask.
            self._snapshot = self._solve()

    def _fold_rows(self, rows: list[float], repeats: bool, now: np.ndarray, t_s: float) -> None:
        batch = np.fromiter(rows, np.float64, len(rows)).reshape(-1, 3)
        full = np.column_stack([batch, self._trail.place(batch[:, 1], now, t_s)])
        # A beacon rarely has two readings in one step; when it does, fold them in
        # rounds so that each round touches each beacon once.
        for pick in rounds(batch[:, 0].astype(np.int64)) if repeats else [None]:
            self._fold(full if pick is None else full[pick])

    def _fold(self, batch: np.ndarray) -> None:
        slot = batch[:, 0].astype(np.int64)
        t, rssi, x, y, z = batch[:, 1], batch[:, 2], batch[:, 3], batch[:, 4], batch[:, 5]
        # Smoothed in dB, where the noise is additive: a deep fade or one lost reading
        # does not throw the range off as the newest reading alone would.
        level = self._level[slot]
        level = np.where(np.isfinite(level), level + _SMOOTHING * (rssi - level), rssi)
        self._level[slot] = level
        d3_sq = self.model.median_distance_sq(level)
        self._range3[slot] = np.sqrt(d3_sq)
        self._range[slot] = np.sqrt(np.maximum(d3_sq - z * z, 0.0))
        values = np.column_stack([t, x, y, z, rssi])
        for fit in self._fits():
            fit.append(slot, values)
        self._detector.append(slot, values)

    # -- output --------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        """Every beacon's estimate as of the last :meth:`add`."""
        if self._snapshot is None:
            with np.errstate(all="ignore"):
                self._snapshot = self._solve()
        return self._snapshot

    def _order(self) -> tuple[tuple[str, ...], np.ndarray]:
        if self._ids is None:
            self._ids = tuple(self._slots)
            self._rows = np.array([self._slots[b] for b in self._ids], dtype=np.int64)
            self._version += 1
        return self._ids, self._rows

    def _solve(self) -> Snapshot:
        ids, slots = self._order()
        self._version += 1
        if not ids:
            empty = np.zeros((0, 2))
            none = np.zeros(0, bool)
            return Snapshot(self._t, ids, empty, empty, np.zeros(0), none, none, empty,
                            np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)), empty,
                            self._version)  # fmt: skip
        current = self._moving if self._moving is not None else self._static
        rows = self._fit_rows(current, slots)
        positions, velocities, cov, trusted, offsets, rivals, placed, velocity_cov = rows
        if self._old is not None:
            # The handover: the old fit's fix wherever the new one has none yet.
            old = self._fit_rows(self._old, slots)
            gap = ~placed & old[6]
            done = placed.all() or self._t - self._handover_t > self.config.handover_max_s
            if done:
                self._old = None
            elif gap.any():
                positions, velocities, cov, trusted, offsets, rivals, placed, velocity_cov = (
                    np.where(gap.reshape((-1,) + (1,) * (a.ndim - 1)), b, a)
                    for a, b in zip(rows, old, strict=True)
                )
        var = cov[:, 0, 0] + cov[:, 1, 1]
        sd = np.where(np.isfinite(var), np.sqrt(np.abs(var)), np.inf)
        # Relative to the 3D range: a target right below the drone is no easier to
        # place than one a few metres off, the altitude sets the scale.
        scale = np.maximum(np.nan_to_num(self._range3[slots], nan=0.0), 1.0)
        placed = placed & np.isfinite(sd)
        trusted = placed & trusted & (sd < self.config.trust_ratio * scale)
        # On a correlated field the walk model fits the field's trend along the path as
        # a velocity (field preset, m = 30, seed 1: a static group declared walking at
        # 50 s, its fixes then 58 m off): there the declaration holds. A correlation
        # along the path but not by place (a drift: the static fit's reading of a group
        # that walks on) is no field, and its variance is not reading noise to the test.
        field = self._static is not None and self._static.field_seen
        if self.config.detect and self._old is None and not field:
            noise = self.model.shadowing_sigma_db**2
            if self._static is not None:
                var_nu, var_u = self._static.noise_var
                noise = max(noise, var_nu + (0.0 if self._static.drift_found else var_u))
            offset = offsets[:, 0] if self._static is not None else np.zeros(len(ids))
            pose_var = self.config.position_sd_m**2
            if self._static is not None and self._static.drifts_on:
                self._detector.walk_on(self._t, self._t - self.config.drift_walk_s)
                self._switch(slots)
            elif self._detector.update(
                self._t, slots, positions, velocities, offset, trusted, noise, pose_var,
                velocity_cov,
            ):  # fmt: skip
                self._switch(slots)
        return Snapshot(self._t, ids, positions, velocities, sd, trusted, placed, rivals,
                        self._range[slots], self._range3[slots], cov, offsets, self._version,
                        self._detector.beacon_moving(slots))  # fmt: skip

    def _fit_rows(
        self, fit: MotionFit | StaticFit | None, slots: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """``fit`` solved now: positions, velocities, covariances, trusted, offsets,
        rivals, placed and the velocities' covariances of ``slots``."""
        if isinstance(fit, MotionFit):
            result = fit.solve(self._t, slots)
            k = len(slots)
            return (result.positions, result.velocities, result.cov, result.trusted,
                    np.full((k, 2), np.nan), np.full((k, 2), np.nan), result.trusted,
                    result.velocity_cov)  # fmt: skip
        assert fit is not None
        static = fit.solve(self._t, slots)
        placed = static.trusted | np.isfinite(static.rivals).all(axis=1)
        # A static fit's velocity is zero by the model: known exactly.
        return (static.positions, np.zeros_like(static.positions), static.cov, static.trusted,
                static.offsets, static.rivals, placed, np.zeros((len(slots), 2, 2)))  # fmt: skip

    def _switch(self, slots: np.ndarray) -> None:
        """The group's state changed: a fresh fit of the other kind from the latest
        readings; the current one stands in until the new one has placed every target."""
        self._old = self._moving if self._moving is not None else self._static
        self._handover_t = self._t
        if self._detector.moving:
            self._moving = MotionFit(
                self.model, self.config.motion, self._cap, pose_var_m2=self.config.position_sd_m**2
            )
            self._static = None
            fit: MotionFit | StaticFit = self._moving
        else:
            self._static = StaticFit(self.model, self.config.static, self._cap, walked=True)
            self._moving = None
            fit = self._static
        d = self._detector
        share = 0.0 if d.moving else self.config.stop_readings_share
        recent = d.recent(slots, d.onset_s + share * (d.since_s - d.onset_s))
        longest = max((len(r) for r in recent), default=0)
        for k in range(longest):
            pick = [i for i, r in enumerate(recent) if len(r) > k]
            fit.append(slots[pick], np.array([recent[i][k] for i in pick]))

    # -- the Locator protocol of drone.strategies.base ------------------------------

    def estimate(self, beacon: str) -> Point | None:
        snap = self.snapshot()
        i = snap.index.get(beacon)
        if i is None or not snap.trusted[i]:
            return None
        return (float(snap.positions[i, 0]), float(snap.positions[i, 1]))

    def estimates(self, beacons: Iterable[str]) -> Mapping[str, Point | None]:
        return {b: self.estimate(b) for b in beacons}
