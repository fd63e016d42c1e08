"""The parameters of the static fit (:mod:`drone.static_fit`)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StaticFitConfig:
    offset_prior_db: float = 3.0
    """Standard deviation of the prior on each beacon's p_t offset (dB), before the
    group's own spread is learned."""
    exponent_prior: float = 0.2
    """Standard deviation of the prior on each beacon's ε offset, likewise."""
    segment_m: float = 2.0
    """Travel (m) per segment of the path, before merging."""
    segments_max: int = 48
    lengths: tuple[float, ...] = (5.0, 2.5, 10.0, 20.0)
    """Correlation lengths (m) tried for the shadowing field; the first is the default."""
    noise_floor_db: float = 0.01
    """The per-reading noise never goes below this (dB): a noise-free radio stays
    well posed."""
    min_readings: int = 8
    refit_s: float = 0.5
    noise_s: float = 5.0
    """How often the noise model is re-estimated (s)."""
    scan_s: float = 3.0
    """A fit is re-checked by a scan this often (s); an untrusted one twice as often."""
    scan_starts: int = 12
    scan_steps: int = 8
    scan_budget: int = 6
    scan_points: int = 160
    margin_min: float = 16.0
    """Cost by which the best fit must beat a distinct rival (a likelihood ratio e^8)."""
    history_max: int = 512
    merge_max: int = 8
    forget_band_m: float = 2.0
    """A full history of a group never seen walking forgets its readings from the
    highest band of this many metres of altitude first: a drone that climbed to cover a
    spread group reads little of the targets' places from up there, and sliding past its
    low readings left fits 13–36 m off in 22 of 30 of the field preset's runs."""
    refit_chunk: int = 64
    """The periodic refit takes this many beacons at a time: its temporaries (a
    history's Jacobians, the segments' C⁻¹) grow with the beacons in one batch, and a
    drone with 2 000 members must not hold them all at once."""
    group_min: int = 4
    """The offsets' prior is learned from the group once this many fits are informed."""
    group_inflation: float = 2.0
    offset_floor_db: float = 0.002
    exponent_floor: float = 0.0002
    noise_group_max: int = 16
    """At most this many trusted fits feed the noise model's likelihood."""
    field_span_m: float = 10.0
    """Readings are taken as independent only once the path has spanned this much travel
    (m): a field shows in readings taken further apart than its correlation length."""
    field_evidence: float = 20.0
    """A correlated field is assumed once it beats independent readings by this much
    in −2 log-likelihood (a likelihood ratio e^10)."""
    place_evidence: float = 5.0
    """A correlation of the residuals is a field of the place (which the drone climbs to
    read anew, and which the motion detector cannot tell from a walk) or a drift in time
    along the path (a group that walks on); the likelihood of each is that of the
    residuals correlated by place or by travel. For a group that has walked, a field
    must beat a drift by this much; for one never seen walking, a drift must beat a
    field by this much; and for a group that has walked to be called walking on
    (:attr:`StaticFit.drifts_on`), the drift must beat the field by this much."""
