"""Synthetic readings for the motion detector's tests: targets walking (or standing) in
[0, 10]², read at 10 Hz from a drone on a given path, the tracker's estimates handed to
the detector as the test says."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from drone.motion_state import MotionDetector
from shared.radio import RadioModel

MODEL = RadioModel(tx_power_dbm=-40.0, path_loss_exponent=2.0, shadowing_sigma_db=2.0)
TARGETS = np.array([[3.0, 7.0], [8.0, 2.0], [6.5, 6.0], [1.0, 1.5]])
Z = 5.0
DT = 0.1


def orbit(t: float) -> tuple[float, float]:
    """A circle of 3 m round (5, 5) at 0.5 m/s."""
    angle = 0.5 * t / 3.0
    return 5.0 + 3.0 * math.cos(angle), 5.0 + 3.0 * math.sin(angle)


def figure_eight(t: float) -> tuple[float, float]:
    """A figure-eight round (5, 5): the speed and direction change all the time."""
    w = 0.5 / 3.0
    return 5.0 + 3.0 * math.sin(w * t), 5.0 + 1.5 * math.sin(2.0 * w * t)


def drive(
    detector: MotionDetector,
    velocities: np.ndarray,
    seconds: float,
    sigma_db: float,
    seed: int,
    t0: float = 0.0,
    start: np.ndarray | None = None,
    tell_velocity: bool = True,
    held: np.ndarray | Callable[[float], np.ndarray] | None = None,
    tag_lag_s: float = 0.0,
    pose_var_m2: float = 0.0,
    path: Callable[[float], tuple[float, float]] = orbit,
    velocity_cov: np.ndarray | None = None,
) -> tuple[list[float], np.ndarray]:
    """Readings of the targets (walking at ``velocities`` from ``start``) from a drone
    on ``path`` (orbiting (5, 5) at 3 m); the tracker's estimate handed to the detector is
    the truth (and, with ``tell_velocity``, the true velocity, or ``held``: a tracker that
    still holds a walk, or one whose walk at time t is ``held(t)``; its covariances
    ``velocity_cov``, None: exact). ``tag_lag_s``: the readings are tagged with where
    the drone was that long before (an autopilot's pose lags its flight), and the
    detector is told the tagged positions' variance ``pose_var_m2``. The times the state
    changed, and where the targets ended."""
    rng = np.random.default_rng(seed)
    where = (TARGETS if start is None else start).copy()
    slots = np.arange(len(where))
    changes = []
    for i in range(round(seconds / DT)):
        t = t0 + i * DT
        x, y = path(t)
        where = where + velocities * DT
        d2 = ((where - (x, y)) ** 2).sum(axis=1) + Z * Z
        rssi = MODEL.mean_rssi(d2) + rng.normal(0.0, sigma_db, len(d2))
        tag_x, tag_y = path(t - tag_lag_s)
        values = np.column_stack(
            [
                np.full(len(d2), t),
                np.full(len(d2), tag_x),
                np.full(len(d2), tag_y),
                np.full(len(d2), Z),
                rssi,
            ]
        )
        detector.append(slots, values)
        told = velocities if tell_velocity else np.zeros_like(velocities)
        if held is not None:
            told = held(t) if callable(held) else held
        offsets = np.zeros(len(where))
        trusted = np.ones(len(where), dtype=bool)
        if detector.update(
            t, slots, where, told, offsets, trusted, sigma_db**2, pose_var_m2, velocity_cov
        ):
            changes.append(t)
    return changes, where
