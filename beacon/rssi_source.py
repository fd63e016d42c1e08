"""Where a beacon's RSSI readings come from: the radio model, or a real radio's text lines.

A source answers ``read(t_s) -> float | None``: the RSSI (dBm) the drone's radio measures
from this beacon at mission time ``t_s``, or ``None`` when there is no new reading.

- :class:`SimulatedRssi` computes it from eq. (4) (:class:`shared.radio.RadioModel`) at the
  3D distance between the beacon (on the ground, at its :mod:`beacon.motion` position) and
  the drone's true pose, with seeded shadowing.
- :mod:`beacon.line_source` reads them from a real radio's text lines.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Protocol

import numpy as np

from beacon.motion import Motion
from shared.errors import RangecoverError
from shared.radio import MAX_DISTANCE_M, RSSI_MAX_DBM, RSSI_MIN_DBM, RadioModel

DronePosition = tuple[float, float, float]


class RssiSourceError(RangecoverError, ValueError):
    """A source or feed was built or used wrongly (a bad beacon id, two streams)."""

    def __init__(self, what: str, rule: str) -> None:
        self.what = what
        self.rule = rule
        super().__init__(f"{what}: {rule}")


class RssiSource(Protocol):
    """A beacon's RSSI readings."""

    def read(self, t_s: float) -> float | None: ...


class SimulatedRssi:
    """The RSSI the drone's radio would measure now: eq. (4) plus seeded shadowing.

    ``drone_position()`` returns the drone's true ``(x, y, z)``, or ``None`` while it is
    unknown (then ``read`` returns ``None``). Readings below ``sensitivity_dbm`` are not
    heard (``None``, counted ``below-sensitivity``); readings above
    :data:`shared.radio.RSSI_MAX_DBM` and drone positions that are not finite are dropped
    and counted (``out-of-range``, ``drone-position``) in :attr:`dropped`.
    """

    def __init__(
        self,
        model: RadioModel,
        motion: Motion,
        rng: np.random.Generator,
        drone_position: Callable[[], DronePosition | None],
        *,
        sensitivity_dbm: float = RSSI_MIN_DBM,
    ) -> None:
        self.model = model
        self.motion = motion
        self.rng = rng
        self.drone_position = drone_position
        self.sensitivity_dbm = max(float(sensitivity_dbm), RSSI_MIN_DBM)
        self.dropped: Counter[str] = Counter()

    def read(self, t_s: float) -> float | None:
        pose = self.drone_position()
        if pose is None:
            return None
        x, y, z = pose
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.dropped["drone-position"] += 1
            return None
        bx, by = self.motion.position(t_s)
        distance = math.sqrt((x - bx) ** 2 + (y - by) ** 2 + z * z)
        rssi = self.model.rssi_dbm(min(distance, MAX_DISTANCE_M), self.rng)
        if rssi < self.sensitivity_dbm:
            self.dropped["below-sensitivity"] += 1
            return None
        if rssi > RSSI_MAX_DBM:
            self.dropped["out-of-range"] += 1
            return None
        return rssi
