"""Where a beacon's RSSI readings come from: the radio model, or a real radio's text lines.

A source answers ``read(t_s) -> float | None``: the RSSI (dBm) the drone's radio measures
from this beacon at mission time ``t_s``, or ``None`` when there is no new reading.

- :class:`SimulatedRssi` computes it with the beacon's simulated channel
  (:mod:`shared.channel`: eq. (4), offsets, shadowing, fading, loss, quantisation) at the
  3D distance between the beacon (on the ground, at its :mod:`beacon.motion` position) and
  the drone's true pose, seeded.
- :mod:`beacon.line_source` reads them from a real radio's text lines.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Protocol

import numpy as np

from beacon.motion import Motion
from shared.channel import BeaconChannel
from shared.errors import RangecoverError
from shared.radio import RSSI_MAX_DBM, RSSI_MIN_DBM, RadioModel
from shared.scenario import RadioConfig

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
    """The RSSI the drone's radio would measure now: the beacon's channel
    (:class:`shared.channel.BeaconChannel`: eq. (4) plus what ``[radio]`` adds) at the 3D
    distance between the beacon (on the ground, at its :mod:`beacon.motion` position) and
    the drone's true pose.

    ``drone_position()`` returns the drone's true ``(x, y, z)``, or ``None`` while it is
    unknown (then ``read`` returns ``None``). Readings the channel loses, readings below
    ``sensitivity_dbm`` (not heard), readings above :data:`shared.radio.RSSI_MAX_DBM` and
    drone positions that are not finite give ``None`` and are counted (``lost``,
    ``below-sensitivity``, ``out-of-range``, ``drone-position``) in :attr:`dropped`.
    Build one with :meth:`for_beacon` (the channel of a scenario's beacon), or from a
    plain :class:`~shared.radio.RadioModel` (the paper's channel).
    """

    def __init__(
        self,
        model: RadioModel | BeaconChannel,
        motion: Motion,
        rng: np.random.Generator,
        drone_position: Callable[[], DronePosition | None],
        *,
        sensitivity_dbm: float = RSSI_MIN_DBM,
    ) -> None:
        if isinstance(model, RadioModel):
            radio = RadioConfig(
                tx_power_dbm=model.tx_power_dbm,
                path_loss_exponent=model.path_loss_exponent,
                shadowing_sigma_db=model.shadowing_sigma_db,
            )
            model = BeaconChannel(radio, 0, 0)
        self.channel = model
        self.motion = motion
        self.rng = rng
        self.drone_position = drone_position
        self.sensitivity_dbm = max(
            float(sensitivity_dbm), model.config.sensitivity_dbm, RSSI_MIN_DBM
        )
        self.dropped: Counter[str] = Counter()

    @classmethod
    def for_beacon(
        cls,
        radio: RadioConfig,
        seed: int,
        index: int,
        motion: Motion,
        drone_position: Callable[[], DronePosition | None],
    ) -> SimulatedRssi:
        """The source of the scenario's beacon number ``index`` (0-based), seeded from
        the mission seed: the same in ``simulate`` and in the beacon processes."""
        channel = BeaconChannel(radio, seed, index)
        return cls(channel, motion, np.random.default_rng([seed, index]), drone_position)

    def read(self, t_s: float) -> float | None:
        pose = self.drone_position()
        if pose is None:
            return None
        x, y, z = pose
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            self.dropped["drone-position"] += 1
            return None
        rssi = self.channel.read((x, y, z), self.motion.position(t_s), self.rng)
        if rssi is None:
            self.dropped["lost"] += 1
            return None
        if rssi < self.sensitivity_dbm:
            self.dropped["below-sensitivity"] += 1
            return None
        if rssi > RSSI_MAX_DBM:
            self.dropped["out-of-range"] += 1
            return None
        return rssi
