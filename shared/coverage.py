"""Coverage judged from truth: is every true target in the camera's footprint, and since when.

The footprint at a step is the disc of radius ``z·tan(φ/2)`` centred under the drone's
true position. :func:`in_view` says, per step, whether every true target lies in it
(within :data:`COVER_REL_TOL`); with ``within = k`` it also asks that the footprint be no
larger than ``k ×`` the radius of Welzl's smallest circle of the true targets at that
step (a drone that climbs to z_max covers everything, uselessly). :func:`held_from` is the
first time from which a per-step condition holds to the end (None if it fails at the
last step), so a target that leaves the footprint and comes back restarts the clock.
:func:`time_to_coverage` composes the two; ``simulate``, the launcher's result and the
analysis of a recording all call it.

A target whose position is unknown at a step (NaN, a recording before its first truth
sample) counts as not in view.
"""

from __future__ import annotations

import math

import numpy as np

from shared.geometry import smallest_enclosing_circle

COVER_REL_TOL = 1e-9
"""A target counts as in view when its distance exceeds the footprint by at most this fraction."""


def footprint_radius(z: np.ndarray | float, camera_fov_rad: float) -> np.ndarray:
    """The footprint radius ``max(z, 0)·tan(φ/2)`` (m) at each altitude."""
    return np.maximum(np.asarray(z, dtype=np.float64), 0.0) * math.tan(0.5 * camera_fov_rad)


def welzl_radii(targets: np.ndarray) -> np.ndarray:
    """(n,) the radius of the smallest circle of each step's targets ((n, m, 2); NaN rows
    are left out; NaN if none is known). Consecutive equal rows are computed once."""
    out = np.full(len(targets), np.nan)
    last_key: bytes | None = None
    last = math.nan
    for i, row in enumerate(np.asarray(targets, dtype=np.float64)):
        known = row[~np.isnan(row[:, 0])]
        if len(known) == 0:
            continue
        key = known.tobytes()
        if key != last_key:
            last, last_key = smallest_enclosing_circle(known).r, key
        out[i] = last
    return out


def in_view(
    drone_xyz: np.ndarray,
    targets: np.ndarray,
    camera_fov_rad: float,
    within: float | None = None,
) -> np.ndarray:
    """(n,) bool: every target of ``targets`` ((n, m, 2)) is in the footprint of the drone
    at ``drone_xyz`` ((n, 3)), and with ``within`` the footprint is at most ``within`` × the
    Welzl radius of the targets."""
    xyz = np.asarray(drone_xyz, dtype=np.float64)
    pts = np.asarray(targets, dtype=np.float64)
    footprint = footprint_radius(xyz[:, 2], camera_fov_rad)
    dist = np.hypot(pts[:, :, 0] - xyz[:, None, 0], pts[:, :, 1] - xyz[:, None, 1])
    with np.errstate(invalid="ignore"):
        inside = dist <= footprint[:, None] * (1.0 + COVER_REL_TOL)
    ok: np.ndarray = np.asarray(inside.all(axis=1))
    if within is not None:
        with np.errstate(invalid="ignore"):
            ok &= footprint <= within * welzl_radii(pts) * (1.0 + COVER_REL_TOL)
    return ok


def held_from(times: np.ndarray, ok: np.ndarray) -> float | None:
    """The first of ``times`` from which ``ok`` holds at every step to the end; None if it
    fails at the last step (or there are no steps)."""
    flags = np.asarray(ok, dtype=bool)
    if len(flags) == 0 or not flags[-1]:
        return None
    bad = np.flatnonzero(~flags)
    return float(times[0 if len(bad) == 0 else bad[-1] + 1])


def time_to_coverage(
    times: np.ndarray,
    drone_xyz: np.ndarray,
    targets: np.ndarray,
    camera_fov_rad: float,
    within: float | None = None,
) -> float | None:
    """The first time from which every true target stays in view to the end (see
    :func:`in_view`; ``within``: in a footprint ≤ that × the Welzl radius); None: never."""
    return held_from(np.asarray(times), in_view(drone_xyz, targets, camera_fov_rad, within))


def view_figures(
    drone_xyz: np.ndarray, targets: np.ndarray, camera_fov_rad: float
) -> tuple[float | None, float | None, float | None]:
    """After the first step with every true target in view: the share of steps with every
    target in view, and the mean and largest footprint / Welzl radius over those steps
    (a camera that keeps the group in view, and how wide it opens to); Nones if every
    target is never in view at once."""
    ok = in_view(drone_xyz, targets, camera_fov_rad)
    first = np.flatnonzero(ok)
    if len(first) == 0:
        return None, None, None
    tail = slice(int(first[0]), None)
    share = float(np.mean(ok[tail]))
    xyz = np.asarray(drone_xyz, dtype=np.float64)[tail]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = footprint_radius(xyz[:, 2], camera_fov_rad) / welzl_radii(np.asarray(targets)[tail])
    finite = ratio[np.isfinite(ratio)]
    if len(finite) == 0:
        return share, None, None
    return share, float(finite.mean()), float(finite.max())


MOVE_EPS_MPS = 1e-3
"""A true target moving slower than this between two steps counts as standing."""


def group_walks(times: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(n,) bool from truth: some target moved faster than :data:`MOVE_EPS_MPS` over the
    step that ends here (False at the first step; a target whose position is unknown at
    either end does not count)."""
    t = np.asarray(times, dtype=np.float64)
    pts = np.asarray(targets, dtype=np.float64)
    out = np.zeros(len(t), dtype=bool)
    if len(t) < 2:
        return out
    step = np.hypot(*(pts[1:] - pts[:-1]).transpose(2, 0, 1))
    dt = np.maximum(np.diff(t), 1e-12)[:, None]
    with np.errstate(invalid="ignore"):
        out[1:] = (step > MOVE_EPS_MPS * dt).any(axis=1)
    return out


def motion_figures(
    times: np.ndarray, targets: np.ndarray, modes: tuple[str, ...] | list[str]
) -> tuple[float | None, float | None]:
    """From truth and the drone's modes: (time from the group's first stop to the drone
    HOVERING over it, time from the group's first walk after that stop to the drone
    FOLLOWING or CRUISING), in seconds; None where the group never stops (walks on) or
    the drone never gets there before the group changes again."""
    t = np.asarray(times, dtype=np.float64)
    walks = group_walks(t, targets)
    mode = np.asarray(modes)
    stops = np.flatnonzero(walks[:-1] & ~walks[1:]) + 1
    if len(stops) == 0:
        return None, None
    stop = int(stops[0])
    again = np.flatnonzero(walks[stop:])
    end = stop + int(again[0]) if len(again) else len(t)
    hover = np.flatnonzero(mode[stop:end] == "HOVERING")
    to_hover = float(t[stop + int(hover[0])] - t[stop]) if len(hover) else None
    if end >= len(t):
        return to_hover, None
    follow = np.flatnonzero(np.isin(mode[end:], ("FOLLOWING", "CRUISING")))
    to_follow = float(t[end + int(follow[0])] - t[end]) if len(follow) else None
    return to_hover, to_follow
