"""The parameters of the strategy ``pursuit`` (:mod:`drone.strategies.pursuit`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PursuitConfig:
    certainty: float = 0.05
    """Stop only once the deciding fixes' standard deviation is below this share of r. On
    the paper's radio (m 10 / 30 / 60 × seeds 1–50, time to converge / lower bound and
    ratio, medians): 0.04 gives 3.83 / 9.64 at σ 2 / 4 dB with ratios 1.0105 / 1.0116,
    0.05 gives 3.49 / 6.93 at 1.0105 / 1.0125, 0.055 gives 3.39 / 6.10 at 1.0109 / 1.0155.
    The noise-free, field and hard runs (seeds 1–10) are the same at 0.04 and 0.05."""
    orbit_share: float = 0.5
    """Radius of the information-gathering orbit, as a share of the circle's radius."""
    min_orbit_m: float = 1.0
    max_orbit_m: float = 5.0
    """The orbit is never wider (an early circle of wild fixes is much too large)."""
    arrive_tol_m: float = 0.005
    """Distance to the centre at which the drone counts as arrived (m)…"""
    arrive_share: float = 0.05
    """…or this share of the centre's uncertainty, if larger."""
    cover_sigmas: float = 2.0
    """Margin of the final altitude: the circle's radius plus this many standard deviations…"""
    cover_floor_m: float = 0.01
    """…plus the drone's offset from the centre and at least this (m): even a noise-free
    estimate of the circle is a fraction of a millimetre small, and the footprint must
    hold the true one."""
    follow_time_s: float = 0.5
    """Time constant of the follow mode's position loop (s)."""
    release: float = 1.5
    """Once certain, the drone stays committed until the uncertainty exceeds this many
    times the threshold (hysteresis: no dithering between orbit and approach)."""
    explore_budget_s: float = 240.0
    """After this long uncertain, commit to the best estimate anyway (and say so)."""
    cover_gate: float = 1.0
    """The drone holds every target's region in view once the widest region's radius is
    at most this many times the circle's; until then it explores low."""
    descend_hold_m: float = 0.5
    """Following, the drone descends only once the altitude it needs is this much lower
    than the one it holds (it climbs at once)."""
    plateau_s: float = 60.0
    plateau_gain: float = 0.05
    """The deciding fixes count as settled once their spread has improved by less than
    this share over the last ``plateau_s`` (more readings would not tell more)."""
    mobile_certainty: float = 0.04
    """A moving group is followed once the deciding fixes' spread is below this share of r."""
    follow_gate: float = 0.1
    """A moving group is held in view once the deciding fixes' spread is below this
    share of r (or once they are followed); until then the drone gathers readings at the
    navigation altitude."""
    mobile_orbit_m: float = 2.5
    """Radius of the information-gathering orbit about a moving centre (m)."""
    mobile_budget_s: float = 45.0
    """After this long uncertain, follow a moving group anyway."""
    cruise_release: float = 0.9
    """Cruising ends once the circle (plus margin) fits this share of the footprint."""
    fixless_grace_s: float = 10.0
    """A beacon still without a fix this long after the start is left out of the circle
    (and keeps the drone from counting as certain) rather than stalling the mission."""
    follow_sigmas: float = 3.5
    """Following, the camera reaches this many radial standard deviations past each fix:
    the moving fits' spread along the line from the drone is about 1.6 times what their
    covariance says (fig7 at 2 dB, seed 1). Fig7 at 2 dB, noise seeds 1–10: every target
    in view 99.5 % of the time after the first full view at 3.5 (97.9 % at 3.0), mean
    footprint ratio 1.14 (1.12)."""
    walk_floor_mps: float = 0.02
    """The least velocity scatter a stand-in static fix of a group that walks on is
    given (m/s)."""
    gate_sigmas: float = 4.0
    """A fix farther than this many standard deviations from its measured range is not used."""
