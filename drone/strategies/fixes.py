"""The fixes a strategy plans with, from the tracker's snapshot: each estimate checked
against its beacon's measured range (a wild fit must not send the drone off), and the
spread of the fixes that decide the circle."""

from __future__ import annotations

import math

import numpy as np

from drone.strategies.base import Point, View
from drone.tracking import Snapshot
from drone.vehicle import Pose


def range_checked(snap: Snapshot, pose: Pose, log_sd: float) -> np.ndarray:
    """Placed fixes no farther from the drone in 3D than their beacon's measured range
    allows (times exp(2·``log_sd``), the readings' and offsets' spread, plus 1 m) as
    they are; any other keeps its bearing and is put at the measured 2D range (the
    range is known far better than the bearing early on, and a wild fit must not send
    the drone off). The test is on the 3D distance, which is what a reading measures:
    near overhead the 2D range √(D² − z²) is 0 for any D ≤ z, and a 2D test would pull
    a good fix 1.3 m off under the drone at 4.5 m onto the drone's own position. NaN
    rows for beacons without a fix."""
    pos = snap.positions
    here = np.array(pose.xy())
    rel = pos - here
    norm = np.hypot(rel[:, 0], rel[:, 1])
    ranges = np.nan_to_num(snap.ranges, nan=0.0)
    ranges3 = np.nan_to_num(snap.ranges3, nan=0.0)
    factor = math.exp(2.0 * log_sd)
    agree = np.hypot(norm, pose.z) <= ranges3 * factor + 1.0
    scaled = here + rel * (ranges / np.maximum(norm, 1e-9))[:, None]
    return np.where((snap.placed & agree)[:, None], pos, scaled)


def gated(snap: Snapshot, view: View, gate_sigmas: float, kept: np.ndarray) -> np.ndarray:
    """The ``kept`` fixes (a moving group's trusted fits) and every fix that agrees with
    its beacon's filtered range (within ``gate_sigmas`` of the range's spread, plus
    0.5 m) as they are; any other keeps its bearing and is put at the filtered range.
    So no estimate is farther than its range says, and the centre of the points is
    never farther from the drone than the largest range (it lies in their convex
    hull): the drone cannot be sent off by a wild fit. A trusted fit stays where it is:
    at altitude the filtered 2D range (√(D² − z²) of a noisy D) is wide, and moving good
    fixes out to it sends the circle and the camera up (fig7 at 2 dB, seed 4: to 27 m).
    NaN rows for beacons without a fix."""
    pos = snap.positions
    d, var = filtered_ranges(snap, view)
    here = np.array(view.pose.xy())
    rel = pos - here
    norm = np.hypot(rel[:, 0], rel[:, 1])
    tol = gate_sigmas * np.sqrt(np.nan_to_num(var, posinf=1e12)) + 0.5
    agree = kept | (np.abs(norm - d) <= tol)
    scaled = here + rel * (d / np.maximum(norm, 1e-9))[:, None]
    return np.where(agree[:, None], pos, scaled)


def filtered_ranges(snap: Snapshot, view: View) -> tuple[np.ndarray, np.ndarray]:
    """Each beacon's filtered range and its variance, in the snapshot's order (the
    newest raw range where the filter has none)."""
    table = view.table
    if table is not None:
        rows = [table.position(b) for b in snap.ids]
        if all(r is not None for r in rows):
            idx = np.array(rows, dtype=np.int64)
            return table.d[idx], table.var[idx]
    filtered = dict(view.ranges)
    d = np.array([filtered[b].d if b in filtered else np.nan for b in snap.ids])
    var = np.array([filtered[b].var if b in filtered else np.inf for b in snap.ids])
    return np.where(np.isfinite(d), d, np.nan_to_num(snap.ranges, nan=0.0)), var


def deciding_sd(
    snap: Snapshot, points: np.ndarray, center: Point, r: float, placed: bool = False
) -> float:
    """The largest standard deviation among the fixes that may decide the circle
    (inf while one is not trusted — or, with ``placed``, not placed)."""
    if not (snap.placed if placed else snap.trusted).all():
        return math.inf
    gap = np.hypot(points[:, 0] - center[0], points[:, 1] - center[1])
    deciding = gap >= r - 3.0 * snap.sd - 0.05
    return float(snap.sd[deciding].max()) if deciding.any() else 0.0
