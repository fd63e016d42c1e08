from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from drone.motion_fit import MotionFit, MotionFitConfig
from drone.segments import PathSegments
from drone.static_fit_config import StaticFitConfig
from drone.static_gls import (
    reading_wls,
    residuals,
    segment_gls,
    segment_means,
    within_segments,
)
from drone.static_noise import field_on_grid, reml
from drone.tracking import GroupTracker, TrackerConfig
from drone.vehicle import Pose
from shared.radio import RadioModel

pytestmark = pytest.mark.pure

TARGETS = np.array([[3.0, 7.0], [8.0, 2.0], [6.5, 6.0], [1.0, 1.5]])
Z = 5.0


def fly(
    tracker: GroupTracker,
    path: list[tuple[float, float]],
    sigma_db: float = 0.0,
    seed: int = 0,
    velocities: np.ndarray | None = None,
    dt: float = 0.1,
    targets: np.ndarray = TARGETS,
    stall: tuple[float, float] | None = None,
) -> None:
    """Readings stamped within ``stall`` (start, end) s are held and delivered together
    at the first step after it, each with its own stamp (a stalled link; the drone steps
    on meanwhile)."""
    rng = np.random.default_rng(seed)
    vel = np.zeros_like(targets) if velocities is None else velocities
    held: list[tuple[str, float, float]] = []
    for i, (x, y) in enumerate(path):
        t = i * dt
        where = targets + vel * t
        d3 = np.sqrt(((where - (x, y)) ** 2).sum(axis=1) + Z * Z)
        rssi = -40.0 - 20.0 * np.log10(d3) + (rng.normal(0.0, sigma_db, len(d3)) if sigma_db else 0)
        readings = [(f"b{j}", float(value), t) for j, value in enumerate(rssi)]
        if stall is not None and stall[0] <= t < stall[1]:
            held, readings = held + readings, []
        else:
            held, readings = [], held + readings
        for beacon, value, stamp in readings:
            tracker.observe(beacon, value, stamp)
        tracker.add(Pose(x, y, Z, 0.0), None, t)


def orbit(
    n: int, radius: float = 3.0, center: tuple[float, float] = (5.0, 5.0)
) -> list[tuple[float, float]]:
    return [
        (
            center[0] + radius * math.cos(0.5 * 0.1 * i / radius),
            center[1] + radius * math.sin(0.5 * 0.1 * i / radius),
        )
        for i in range(n)
    ]


def test_noise_free_fixes_are_exact_and_certain() -> None:
    # p_t and ε offsets are estimated too: with four beacons, the offsets prior is
    # learned (empirical Bayes) once all four have placed their own offsets
    tracker = GroupTracker(RadioModel(), TrackerConfig())
    fly(tracker, orbit(400))
    snap = tracker.snapshot()
    assert snap.trusted.all()
    np.testing.assert_allclose(snap.positions, TARGETS, atol=1e-6)
    assert snap.sd.max() < 0.01
    assert tracker.estimate("b0") == pytest.approx(tuple(TARGETS[0]), abs=1e-6)


def test_readings_that_arrive_seconds_late_are_placed_where_they_were_taken() -> None:
    # 3 s of readings (30 steps' flight, 1.5 m at 0.5 m/s) arrive in one step.
    tracker = GroupTracker(RadioModel(), TrackerConfig())
    fly(tracker, orbit(400), stall=(5.0, 8.0))
    snap = tracker.snapshot()
    np.testing.assert_allclose(snap.positions, TARGETS, atol=1e-6)
    assert snap.sd.max() < 0.01


def test_a_straight_path_is_never_trusted() -> None:
    tracker = GroupTracker(RadioModel(), TrackerConfig())
    fly(tracker, [(0.1 * i, 0.0) for i in range(100)])
    snap = tracker.snapshot()
    assert not snap.trusted.any()  # the mirror image explains the ranges equally well
    assert tracker.estimate("b0") is None


@pytest.mark.parametrize("sigma_db", [2.0, 4.0])
def test_noisy_fixes_converge_and_their_spread_is_honest(sigma_db: float) -> None:
    tracker = GroupTracker(RadioModel(shadowing_sigma_db=sigma_db), TrackerConfig())
    fly(tracker, orbit(3000, radius=4.0), sigma_db=sigma_db, seed=3)
    snap = tracker.snapshot()
    error = np.hypot(*(snap.positions - TARGETS).T)
    # placed: a fit with its covariance (the offsets are unknown to the drone, so a
    # rival basin a few units of cost away may stay open: not "trusted" then)
    assert snap.placed.all()
    assert error.max() < 0.6
    # The stated standard deviation is of the order of the real error (not 10× smaller).
    assert np.median(error / snap.sd) < 3.0


def test_the_fix_is_not_pulled_toward_the_drone() -> None:
    tracker = GroupTracker(RadioModel(shadowing_sigma_db=2.0), TrackerConfig())
    fly(tracker, orbit(3000, radius=4.0), sigma_db=2.0, seed=5)
    snap = tracker.snapshot()
    center = np.array([5.0, 5.0])
    pulled = np.hypot(*(TARGETS - center).T) - np.hypot(*(snap.positions - center).T)
    # in each fix's own standard deviations: a bias would show in all four alike
    assert abs(float(np.mean(pulled / snap.sd))) < 1.0


def test_moving_targets_are_tracked_with_their_velocity() -> None:
    velocities = np.array([[0.1, 0.0], [0.05, 0.0], [0.2, 0.0], [0.0, 0.0]])
    tracker = GroupTracker(RadioModel(), TrackerConfig(mobile=True))
    fly(tracker, orbit(300), velocities=velocities)
    snap = tracker.snapshot()
    now = TARGETS + velocities * 29.9
    np.testing.assert_allclose(snap.positions, now, atol=1e-4)
    np.testing.assert_allclose(snap.velocities, velocities, atol=1e-5)


def test_forget_and_rejoin() -> None:
    tracker = GroupTracker(RadioModel(), TrackerConfig())
    fly(tracker, orbit(400))
    tracker.forget("b1")
    assert "b1" not in tracker.snapshot().ids
    assert tracker.estimate("b1") is None
    fly(tracker, orbit(400))
    assert tracker.snapshot().trusted.all()


def test_many_beacons_grow_the_arrays() -> None:
    tracker = GroupTracker(RadioModel(), TrackerConfig(), capacity=2)
    for i in range(40):
        tracker.observe(f"x{i}", -55.0, 0.0)
    tracker.add(Pose(0.0, 0.0, Z, 0.0), None, 0.0)
    assert len(tracker.snapshot().ids) == 40


# -- the moving group (drone.motion_fit) -----------------------------------------------

DRIFT = np.array([[0.1, 0.0], [0.05, 0.0], [0.2, 0.0], [0.0, 0.0]])


def test_a_moving_target_seen_from_a_straight_leg_is_not_trusted() -> None:
    tracker = GroupTracker(RadioModel(), TrackerConfig(mobile=True))
    # (a scan starts some fits on the drone's line, where the normal matrix is singular)
    fly(tracker, [(0.05 * i - 5.0, -3.0) for i in range(300)], velocities=DRIFT)
    snap = tracker.snapshot()
    assert not snap.trusted.any()  # the mirror image fits as well
    assert np.isfinite(snap.positions).all()


@pytest.mark.parametrize("seed", [1, 2])
def test_moving_targets_under_two_db_are_placed_within_their_spread(seed: int) -> None:
    tracker = GroupTracker(RadioModel(shadowing_sigma_db=2.0), TrackerConfig(mobile=True))
    fly(tracker, orbit(600, radius=4.0), sigma_db=2.0, seed=seed, velocities=DRIFT)
    snap = tracker.snapshot()
    now = TARGETS + DRIFT * 59.9
    error = np.hypot(*(snap.positions - now).T)
    assert snap.trusted.sum() >= 2  # trust also needs the mirror image ruled out
    assert np.median(error) < 1.0 and error.max() < 2.0  # the fastest is 13 m off by now
    assert (error < 4.0 * snap.sd + 0.2).all()  # the stated spread is honest
    assert np.abs(snap.velocities - DRIFT).max() < 0.06


def test_the_group_prior_learns_the_common_direction() -> None:
    # The four targets all drift along +X: the cross-track velocity of each is learned
    # tighter with the group's prior than with the plain N(0, 0.2²) one.
    errors = {}
    for group in (False, True):
        tracker = GroupTracker(RadioModel(shadowing_sigma_db=2.0), TrackerConfig(mobile=True))
        assert tracker._moving is not None
        tracker._moving.config = replace(tracker._moving.config, group_prior=group)
        fly(tracker, orbit(900, radius=4.0), sigma_db=2.0, seed=4, velocities=DRIFT)
        errors[group] = np.abs(tracker.snapshot().velocities[:, 1]).mean()
    assert errors[True] < errors[False]


def test_a_long_history_is_thinned_and_still_fits() -> None:
    config = MotionFitConfig(history_max=256)
    fit = MotionFit(RadioModel(), config, capacity=4, history=16)
    slots = np.arange(4)
    path = orbit(1200)  # forty minutes' worth would also fit: the oldest are forgotten
    for i, (x, y) in enumerate(path):
        t = 0.1 * i
        where = TARGETS + DRIFT * t
        d3 = np.sqrt(((where - (x, y)) ** 2).sum(axis=1) + Z * Z)
        rssi = -40.0 - 20.0 * np.log10(d3)
        fit.append(slots, np.column_stack([np.full(4, t), np.full(4, x), np.full(4, y),
                                           np.full(4, Z), rssi]))  # fmt: skip
        result = fit.solve(t, slots)
    assert int(fit._n.max()) <= 256
    np.testing.assert_allclose(result.positions, TARGETS + DRIFT * 119.9, atol=5e-3)
    assert result.trusted.all()


def test_forget_a_moving_target() -> None:
    tracker = GroupTracker(RadioModel(), TrackerConfig(mobile=True))
    fly(tracker, orbit(200), velocities=DRIFT)
    tracker.forget("b2")
    assert "b2" not in tracker.snapshot().ids and tracker.estimate("b2") is None
    assert tracker.snapshot().trusted.all()


def test_the_refit_in_chunks_gives_the_fits_of_one_batch() -> None:
    # 40 beacons at 2 dB, refitted 7 at a time and all at once: each beacon's fit is its
    # own, so the chunks change only how much the refit holds at a time.
    targets = np.random.default_rng(3).uniform(0.0, 10.0, (40, 2))
    snaps = []
    for chunk in (7, 1000):
        config = TrackerConfig(static=StaticFitConfig(refit_chunk=chunk))
        tracker = GroupTracker(RadioModel(shadowing_sigma_db=2.0), config)
        fly(tracker, orbit(300), sigma_db=2.0, seed=4, targets=targets)
        snaps.append(tracker.snapshot())
    chunked, whole = snaps
    assert chunked.trusted.sum() >= 20  # the refit had fits to refine
    np.testing.assert_array_equal(chunked.trusted, whole.trusted)
    np.testing.assert_allclose(chunked.positions, whole.positions, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(chunked.cov, whole.cov, rtol=1e-9, atol=1e-12)


def test_without_a_field_the_segment_gls_is_least_squares_on_the_readings() -> None:
    # With σ_u² = 0 the segment means' covariance is diagonal (σ_ν²/n), so their GLS plus
    # the within-segment part is weighted least squares on the readings themselves.
    model = RadioModel(shadowing_sigma_db=2.0)
    rng = np.random.default_rng(5)
    k, h = 3, 200
    x, y = rng.uniform(-5.0, 15.0, (2, k, h))
    z = np.full((k, h), Z)
    w = rng.integers(0, 4, (k, h)).astype(np.float64)  # merged readings, and padding
    seg = np.sort(rng.integers(0, 12, (k, h)), axis=1)
    theta = np.column_stack([TARGETS[:k], rng.normal(0.0, 1.0, k), rng.normal(0.0, 0.1, k)])
    rho = (x - theta[:, 0:1]) ** 2 + (y - theta[:, 1:2]) ** 2 + z * z
    p = model.mean_rssi(rho) + rng.normal(0.0, 2.0, (k, h))
    e, jac = residuals(model, theta, x, y, z, p)
    var = 4.0
    n, mean_e, mean_j = segment_means(e, jac, w, seg, 12)
    a_in, b_in, sq_in = within_segments(e, jac, w, n, mean_e, mean_j)
    cinv = np.zeros((k, 12, 12))
    cinv[:, range(12), range(12)] = n / var
    chi_seg, a_seg, b_seg = segment_gls(mean_e, mean_j, cinv)
    chi, a, b = reading_wls(model, theta, x, y, z, p, w, var)
    assert (n > 0).sum(axis=1).min() >= 10  # the readings span the segments
    np.testing.assert_allclose(a, a_seg + a_in / var, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(b, b_seg + b_in / var, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(chi, chi_seg + sq_in / var, rtol=1e-9)
    # …and the Jacobian is the residual's: a small step of θ changes the residuals by
    # −J·step (e = rssi − model), to first order.
    step = np.array([1e-6, -2e-6, 1e-6, 1e-7])
    moved, _ = residuals(model, theta + step, x, y, z, p)
    np.testing.assert_allclose(moved - e, -jac @ step, rtol=0.0, atol=1e-9)


def _correlated_residuals(by_place: bool, seed: int) -> tuple[float, float, bool, float]:
    """Residuals of 6 beacons read over three laps of a 3 m orbit (0.5 m/s, 10 Hz):
    a Gaussian field of the place (σ 2 dB, about 3 m) or a drift in time (σ 2 dB,
    about 20 s), plus 1 dB of reading noise, and the noise model's verdict on them
    with each prior: (σ_u², L, along the path) for a group that walked and, last, the
    along-path verdict for one never seen walking."""
    rng = np.random.default_rng(seed)
    cfg = StaticFitConfig()
    path = PathSegments(cfg.segment_m, cfg.segments_max)
    t = np.arange(0.0, 3 * 2 * math.pi * 3.0 / 0.5, 0.1)
    where = np.column_stack([5 + 3 * np.cos(t / 6.0), 5 + 3 * np.sin(t / 6.0), np.full(len(t), Z)])
    seg = np.zeros(len(t), dtype=np.int64)
    for i, p in enumerate(where):
        seg[i], merged = path.add(p)
        if merged:
            seg[:i] //= 2
    k, features = 6, 64
    # Random Fourier features of a squared-exponential process, one draw per beacon.
    scale = 3.0 if by_place else 20.0
    omega = rng.normal(0.0, 1.0 / scale, (k, features, 2 if by_place else 1))
    phase = rng.uniform(0.0, 2 * math.pi, (k, features))
    at = where[:, :2] if by_place else t[:, None]
    field = 2.0 * math.sqrt(2.0 / features) * np.cos(omega @ at.T + phase[:, :, None]).sum(1)
    e_all = field + rng.normal(0.0, 1.0, field.shape)
    jac_all = np.zeros((k, len(t), 4))
    w = np.ones_like(e_all)
    n, e, jac = segment_means(e_all, jac_all, w, np.broadcast_to(seg, e_all.shape), len(path))
    fixed = np.broadcast_to(np.eye(4), (k, 4, 4))
    mean_sq = float((e[n > 0] ** 2).mean())

    def cost(var_u: float, length: float, along: bool) -> float:
        return reml(path.kernel(var_u, length, along), n, e, jac, fixed, 1.0)

    args = (cost, mean_sq, cfg.lengths, cfg.lengths[0], 1.0, cfg.field_evidence)
    walked = field_on_grid(*args, cfg.place_evidence)
    never = field_on_grid(*args, -cfg.place_evidence)
    return walked[0], walked[1], walked[2], never[2]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_field_is_told_from_a_drift_by_the_places_the_drone_comes_back_to(seed: int) -> None:
    # A field has the same value where the orbit comes back, a drift (a group that walks
    # on while the static fit holds it still) does not: the correlation by place or by
    # travel explains the residuals better, whichever the prior.
    var_u, _, along, along_never = _correlated_residuals(by_place=True, seed=seed)
    assert var_u > 0.0
    assert not along and not along_never
    var_u, _, along, along_never = _correlated_residuals(by_place=False, seed=seed)
    assert var_u > 0.0
    assert along and along_never
