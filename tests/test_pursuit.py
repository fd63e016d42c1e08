"""The default strategy ``pursuit``: regressions on small missions, the moving group, the
cruising mode, and commands that stay finite whatever the readings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drone.core import Decision, DroneCore, Mode
from drone.ranging import Range
from drone.strategies import make_strategy
from drone.strategies.base import StrategyConfig, View
from drone.strategies.estimates import WarmCircle
from drone.strategies.fixes import gated, range_checked
from drone.strategies.pursuit import PursuitConfig, PursuitStrategy
from drone.tracking import Snapshot
from drone.vehicle import Pose, Unicycle
from groundstation.experiments.runs import CaseTask, case_scenario, lower_bound_s
from groundstation.simulate import simulate
from shared.geometry import Point, smallest_enclosing_circle
from shared.radio import RadioModel
from shared.scenario import Scenario, parse_scenario

pytestmark = pytest.mark.pure


def static(m: int, seed: int, sigma_db: float = 0.0, duration_s: float = 120.0) -> Scenario:
    return parse_scenario(
        {
            "mission": {"name": "t", "duration_s": duration_s, "seed": seed, "dt_s": 0.1},
            "drone": {"start": [0.0, 0.0], "heading_rad": 1.5 * math.pi, "strategy": "pursuit"},
            "radio": {"shadowing_sigma_db": sigma_db, "rate_hz": 10.0},
            "targets": {"count": m, "area": [0.0, 0.0, 10.0, 10.0]},
        },
        f"static m={m} seed={seed}",
    )


def mobile(seed: int, sigma_db: float = 0.0, duration_s: float = 120.0) -> Scenario:
    """The paper's Fig. 7 case: ten targets drifting +X at speeds drawn from [0, 0.2] m/s."""
    return parse_scenario(
        {
            "mission": {"name": "t", "duration_s": duration_s, "seed": seed, "dt_s": 0.1},
            "drone": {"start": [0.0, 0.0], "heading_rad": 1.5 * math.pi, "strategy": "pursuit"},
            "radio": {"shadowing_sigma_db": sigma_db, "rate_hz": 10.0},
            "targets": {"count": 10, "speed_range": [0.0, 0.2], "direction_rad": 0.0},
        },
        f"mobile seed={seed}",
    )


def gaps(run_times: np.ndarray, poses: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Largest distance to a target minus the current Welzl radius, per step."""
    out = []
    for p, group in zip(poses, targets, strict=True):
        circle = smallest_enclosing_circle(group)
        out.append(np.max(np.hypot(*(group - p[:2]).T)) - circle.r)
    return np.array(out)


# -- static groups -------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_noise_free_small_group_converges_near_the_optimum(seed: int) -> None:
    run = simulate(static(10, seed))
    assert run.goal_reached
    assert run.result.ratio is not None and run.result.ratio <= 1.02
    assert run.result.covered
    # With room to spare: the footprint (centred under the drone, a few mm off the centre)
    # must hold the true group, not only the estimated circle.
    spare = run.result.footprint_radius_m - run.result.radius_m
    assert spare >= 0.5 * PursuitConfig().cover_floor_m


@pytest.mark.parametrize(("m", "seed"), [(60, 2), (30, 2)])
def test_noise_free_start_arc_places_every_target(m: int, seed: int) -> None:
    # Noise-free, the start's arc places every target (exact ranges from three places):
    # the drone flies straight to the optimum and stops within the lower bound, the
    # straight path at v̄ after the turn. (Readings pooled per 2 m of path as one
    # unknown-field value each wait for 2 m segments: 29 s, 1.75 × the bound, m = 60.)
    scenario = static(m, seed, duration_s=60.0)
    run = simulate(scenario)
    d = scenario.drone
    bound = lower_bound_s(d.start, d.heading_rad, run.result.optimal_center, d.v_max, d.u_max)
    assert run.goal_reached and run.result.covered
    assert run.stop_time_s is not None and run.stop_time_s <= bound
    assert run.result.ratio is not None and run.result.ratio <= 1.001


@pytest.mark.parametrize("seed", [1, 2])
def test_two_db_shadowing_converges_close_to_the_optimum(seed: int) -> None:
    run = simulate(static(10, seed, sigma_db=2.0, duration_s=400.0))
    assert run.goal_reached
    assert run.result.ratio is not None and run.result.ratio <= 1.10


@pytest.mark.parametrize("seed", [5, 34])
def test_four_db_shadowing_stops_on_the_data_within_seven_lower_bounds(seed: int) -> None:
    # σ 4 dB: the stop is the deciding spread below 5 % of r, not the budget or the
    # plateau. At 4 % of r these two runs stopped at 9.09 / 9.61 × the lower bound
    # (ratios 1.0075 / 1.0063); at 5 %, 6.52 / 6.44 × (1.0035 / 1.0078).
    scenario = static(10, seed, sigma_db=4.0, duration_s=400.0)
    run = simulate(scenario)
    d = scenario.drone
    bound = lower_bound_s(d.start, d.heading_rad, run.result.optimal_center, d.v_max, d.u_max)
    assert run.goal_reached and run.result.covered
    assert run.result.time_to_converge_s is not None
    assert run.result.time_to_converge_s <= 7.0 * bound
    assert run.result.ratio is not None and run.result.ratio <= 1.016


def test_independent_readings_are_gathered_at_z_min_then_the_group_is_covered() -> None:
    # σ 2 dB, i.i.d.: once the noise model (from enough fits) finds no correlated field,
    # the drone orbits at z_min, where a reading's horizontal information is largest,
    # and climbs to the footprint that holds every region only once it is certain.
    scenario = static(10, 1, sigma_db=2.0, duration_s=200.0)
    run = simulate(scenario)
    assert run.goal_reached and run.result.covered
    stop = run.stop_time_s
    assert stop is not None
    navigating = [i for i, m in enumerate(run.modes) if m == Mode.NAVIGATING.value]
    gathered = run.poses[navigating[len(navigating) // 2] : navigating[-1], 2]
    assert np.median(gathered) == pytest.approx(scenario.drone.z_min_m, abs=0.05)
    # At the navigation altitude this group took 172 s (10 × the lower bound) and ended
    # with a footprint 1.2 × its radius.
    assert stop <= 90.0
    assert run.result.footprint_ratio is not None and run.result.footprint_ratio <= 1.15


# -- a moving group ------------------------------------------------------------------


def test_noise_free_pursuit_of_a_moving_welzl_centre() -> None:
    run = simulate(mobile(seed=2, duration_s=90.0))
    assert run.modes[-1] == Mode.FOLLOWING
    late = run.times >= 60.0
    gap = gaps(run.times[late], run.poses[late], run.targets[late])
    assert gap.mean() < 0.02
    assert gap.max() < 0.1


class RecordingCore(DroneCore):
    """The core, keeping (distance from the drone to its goal, largest range) per step."""

    def __init__(self, scenario: Scenario, strategy: str | None = None) -> None:
        super().__init__(scenario, strategy)
        self.goals: list[tuple[float, float]] = []

    def step(self, t_s: float, pose: Pose) -> Decision:
        decision = super().step(t_s, pose)
        if decision.center is not None and decision.max_range_m is not None:
            self.goals.append((math.dist(decision.center, pose.xy()), decision.max_range_m))
        return decision


def test_moving_group_under_two_db_stays_close_and_never_flies_off() -> None:
    cores: list[RecordingCore] = []

    def factory(scenario: Scenario, strategy: str | None) -> DroneCore:
        cores.append(RecordingCore(scenario, strategy))
        return cores[-1]

    run = simulate(mobile(seed=3, sigma_db=2.0), core_factory=factory)
    late = run.times >= 60.0
    gap = gaps(run.times[late], run.poses[late], run.targets[late])
    assert gap.mean() < 0.6  # measured ~0.15 for this seed; the 7-parameter fit diverged
    # The goal is always within the largest filtered range (plus its noise): no estimate
    # can send the drone away from the group.
    assert all(d <= r + 3.0 for d, r in cores[0].goals)


def test_a_moving_group_under_two_db_is_kept_in_view() -> None:
    # The Fig. 7 group at 2 dB: every fit (trusted or not) is held with its spread along
    # the line from the drone. Holding the navigation altitude while any fit is untrusted
    # (the margin over a mirror basin comes and goes as the drone follows a straight
    # track) keeps every target in view 35 % of the time for this seed.
    scenario = case_scenario(CaseTask("fig7.toml", "pursuit", 2.0, 1))
    run = simulate(scenario, to_end=True)
    share, ratio = run.result.in_view_share, run.result.footprint_ratio_mean
    assert share is not None and share >= 0.97
    assert ratio is not None and ratio <= 1.2


def snapshot_of(
    positions: list[Point],
    trusted: list[bool],
    sd: float = 0.3,
    velocities: list[Point] | None = None,
    t_s: float = 0.0,
) -> Snapshot:
    k = len(positions)
    pos = np.array(positions, dtype=np.float64)
    vel = np.full((k, 2), 0.1) if velocities is None else np.array(velocities, dtype=np.float64)
    cov = np.repeat((sd * sd * np.eye(2))[None], k, axis=0)
    nan = np.full((k, 2), np.nan)
    ranges = np.hypot(pos[:, 0], pos[:, 1])
    return Snapshot(t_s, tuple(f"b{i}" for i in range(k)), pos, vel,
                    np.full(k, sd * math.sqrt(2.0)), np.array(trusted), np.array(trusted),
                    nan, ranges, ranges, cov, nan)  # fmt: skip


def test_a_trusted_moving_fix_is_not_moved_to_its_filtered_range() -> None:
    # At altitude the filtered 2D range is wide (√(D² − z²) of a noisy D): moving a good
    # fix out to it sends the circle and the camera up (fig7, 2 dB, seed 4: to 27 m).
    strategy = PursuitStrategy(StrategyConfig.from_scenario(mobile(1)))
    snap = snapshot_of([(6.0, 0.0), (0.0, 6.0)], [True, False])
    far = Range(18.0, 0.0, 0.01)
    view = View(0.0, Pose(0.0, 0.0, 20.0, 0.0), [("b0", far), ("b1", far)], strategy.make_tracker())
    points = gated(snap, view, PursuitConfig().gate_sigmas, snap.trusted)
    np.testing.assert_allclose(points[0], (6.0, 0.0))  # trusted: as it is
    np.testing.assert_allclose(points[1], (0.0, 18.0))  # untrusted: at its range


def test_a_fix_near_overhead_is_checked_against_the_3d_range() -> None:
    # The drone at 4.5 m, a target 1.3 m off (3D range 4.68 m): its smoothed reading
    # says 4.45 m, so the 2D range √(D² − z²) is 0. The fix agrees with the 3D range and
    # stays where it is; one 9 m off does not, and is put at the 2D range on its bearing.
    snap = snapshot_of([(1.3, 0.0), (0.0, 9.0)], [True, True])
    d3 = np.array([4.45, 4.45])
    snap = Snapshot(snap.t_s, snap.ids, snap.positions, snap.velocities, snap.sd,
                    snap.trusted, snap.placed, snap.rivals, np.zeros(2), d3, snap.cov,
                    snap.offsets)  # fmt: skip
    points = range_checked(snap, Pose(0.0, 0.0, 4.5, 0.0), log_sd=0.01)
    np.testing.assert_allclose(points[0], (1.3, 0.0))
    np.testing.assert_allclose(points[1], (0.0, 0.0), atol=1e-9)


def test_an_untrusted_moving_fix_is_held_in_view_by_its_spread() -> None:
    strategy = PursuitStrategy(StrategyConfig.from_scenario(mobile(1)))
    snap = snapshot_of([(6.0, 0.0), (0.0, 8.0)], [True, False], sd=0.5)
    reach = strategy._follow_reach(snap, snap.positions, (0.0, 0.0))
    k = PursuitConfig().follow_sigmas
    np.testing.assert_allclose(reach, [6.0 + k * 0.5, 8.0 + k * 0.5])


def test_a_static_fix_standing_in_for_a_target_that_walks_on_moves_with_the_group() -> None:
    # After the group walks on, the tracker's old static fit stands in for a target the
    # new moving fit has not placed yet: it is carried at the group's velocity, and its
    # spread grows with the time since (fed to the camera).
    strategy = PursuitStrategy(StrategyConfig.from_scenario(mobile(1)))
    strategy._start_s = 0.0
    snap = snapshot_of([(6.0, 0.0), (0.0, 6.0)], [True, True], velocities=[(0.1, 0.0), (0.0, 0.0)],
                       t_s=10.0)  # fmt: skip
    shift, var = strategy._walked(snap)
    np.testing.assert_allclose(shift, [(0.0, 0.0), (1.0, 0.0)])
    floor = PursuitConfig().walk_floor_mps
    np.testing.assert_allclose(var, [0.0, (floor * 10.0) ** 2])


# -- cruising --------------------------------------------------------------------------

SPREAD = [(-40.0, 0.0), (40.0, 0.0), (0.0, 15.0), (5.0, -20.0)]


def spread(velocity: float = 0.0) -> Scenario:
    beacons = [
        {"id": f"b{i}", "position": list(p), "velocity": [velocity, 0.0]}
        for i, p in enumerate(SPREAD)
    ]
    return parse_scenario(
        {
            "mission": {"name": "spread", "duration_s": 600.0},
            "drone": {"strategy": "pursuit", "start": [0.0, -30.0], "z_max_m": 30.0},
            "beacon": beacons,
        },
        "spread.toml",
    )


def fly(
    sc: Scenario, seconds: float, velocity: float = 0.0
) -> tuple[list[Decision], dict[int, list[float]]]:
    """Fly ``sc`` noise-free; (decisions, times each target was in the camera's view)."""
    core = DroneCore(sc)
    core.command("start")
    d = sc.drone
    car = Unicycle.for_drone(d)
    model = RadioModel.from_config(sc.radio)
    half = math.tan(0.5 * d.camera_fov_rad)
    seen: dict[int, list[float]] = {i: [] for i in range(len(SPREAD))}
    decisions: list[Decision] = []
    for k in range(round(seconds / 0.1)):
        t = 0.1 * k
        p = car.pose
        for i, (x, y) in enumerate(SPREAD):
            x += velocity * t
            core.observe(f"b{i}", model.rssi_dbm(math.hypot(p.x - x, p.y - y, p.z)), t)
            if math.hypot(p.x - x, p.y - y) <= p.z * half:
                seen[i].append(t)
        decision = core.step(t, p)
        decisions.append(decision)
        car.apply(car.limit(decision.command), 0.1)
    return decisions, seen


@pytest.mark.parametrize("velocity", [0.0, 0.1])
def test_a_group_too_spread_for_z_max_is_cruised_and_every_target_revisited(
    velocity: float,
) -> None:
    decisions, seen = fly(spread(velocity), 420.0, velocity)
    cruising = [i for i, d in enumerate(decisions) if d.mode == Mode.CRUISING]
    assert cruising and cruising[0] < 100  # decided within seconds, noise-free
    assert all(d.mode == Mode.CRUISING for d in decisions[cruising[0] :])
    # it climbs to z_max first (vertical alone), then flies the orbit
    climb = [d.command for d in decisions[cruising[0] : cruising[0] + 20]]
    assert all(c.w > 0 and c.u == 0 and c.v == 0 for c in climb)
    revisit = decisions[-1].revisit_s
    assert revisit is not None
    # 80 m apart: r = 40 m, footprint 30 m at z_max = 30 m: one ring at 15 m
    speed = 0.5 - velocity
    assert revisit == pytest.approx(2 * math.pi * 15.0 / speed, rel=0.01)
    # once on the orbit (climb 25 s + reaching the ring), every target is in view at
    # least once in every window of revisit_s
    settled = 120.0
    for times in seen.values():
        ts = np.array([t for t in times if t >= settled])
        assert len(ts)
        edges = np.concatenate([[settled], ts, [419.9]])
        assert np.diff(edges).max() <= revisit


def test_rings_sweep_the_whole_disc_of_a_very_wide_group() -> None:
    sc = spread()
    strategy = make_strategy("pursuit", sc)
    assert isinstance(strategy, PursuitStrategy)
    cover = strategy.config.max_footprint_m
    for need in (35.0, 54.0, 60.0, 100.0, 250.0):
        rings = strategy.rings(need)
        assert rings == sorted(rings, reverse=True)
        # every distance from the centre in [0, need] is within the footprint of a ring
        q = np.linspace(0.0, need, 2001)
        near = np.min(np.abs(q[:, None] - np.array(rings)[None, :]), axis=1)
        assert near.max() <= cover
        assert strategy.revisit_s(need) >= 2 * math.pi * sum(rings) / sc.drone.v_max


def test_cruising_ends_and_the_drone_descends_when_the_group_fits_again() -> None:
    sc = spread()
    strategy = make_strategy("pursuit", sc)
    assert isinstance(strategy, PursuitStrategy)
    cover = strategy.config.max_footprint_m
    assert strategy._cruise.too_spread(1.01 * cover, 0.0)
    assert strategy._cruise.too_spread(0.95 * cover, 0.0)  # hysteresis
    assert not strategy._cruise.too_spread(0.85 * cover, 0.0)


# -- the warm-started circle -----------------------------------------------------------


def test_warm_circle_is_welzls_circle() -> None:
    rng = np.random.default_rng(4)
    warm = WarmCircle()
    points = rng.uniform(0, 10, (200, 2))
    for _ in range(300):
        points = points + rng.normal(0, 0.05, points.shape)
        if rng.random() < 0.05:
            points[rng.integers(200)] += rng.normal(0, 5, 2)  # a jump
        got, want = warm(points), smallest_enclosing_circle(points)
        assert got.r == pytest.approx(want.r, rel=1e-9)
        assert math.dist((got.x, got.y), (want.x, want.y)) < 1e-7 * max(want.r, 1)


# -- no NaN or inf ever in a command ---------------------------------------------------

readings = st.lists(
    st.tuples(
        st.sampled_from(["b0", "b1", "b2", "x/y", ""]),
        st.one_of(
            st.floats(-120.0, 10.0),
            st.floats(allow_nan=True, allow_infinity=True),
            st.sampled_from([-200.0, 50.0, -40.0]),
        ),
        st.floats(0.0, 0.3),
    ),
    max_size=12,
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    steps=st.lists(
        st.tuples(
            readings,
            st.floats(-50.0, 50.0),
            st.floats(-50.0, 50.0),
            st.floats(0.0, 40.0),
            st.floats(-10.0, 10.0),
        ),
        min_size=1,
        max_size=40,
    ),
    mobile_group=st.booleans(),
    sigma=st.sampled_from([0.0, 2.0]),
)
def test_commands_are_always_finite_and_within_limits(
    steps: list[tuple[list[tuple[str, float, float]], float, float, float, float]],
    mobile_group: bool,
    sigma: float,
) -> None:
    beacons = [{"id": f"b{i}", "position": [float(i), 0.0]} for i in range(3)]
    if mobile_group:
        beacons[0]["velocity"] = [0.1, 0.0]
    sc = parse_scenario(
        {
            "drone": {"strategy": "pursuit"},
            "radio": {"shadowing_sigma_db": sigma},
            "beacon": beacons,
        },
        "random.toml",
    )
    core = DroneCore(sc)
    core.command("start")
    d = sc.drone
    for k, (batch, x, y, z, heading) in enumerate(steps):
        t = 0.1 * k
        for beacon, rssi, dt in batch:
            core.observe(beacon, rssi, t - dt)
        decision = core.step(t, Pose(x, y, z, heading))
        c = decision.command
        assert all(math.isfinite(v) for v in (c.u, c.v, c.w))
        assert abs(c.u) <= d.u_max + 1e-12 and 0.0 <= c.v <= d.v_max + 1e-12
        assert abs(c.w) <= d.w_max + 1e-12
        if decision.center is not None:
            assert all(math.isfinite(v) for v in decision.center)


def test_the_same_mission_flies_the_same() -> None:
    # Determinism: the same scenario and seed give the same flight, step for step.
    a = simulate(mobile(seed=5, sigma_db=2.0, duration_s=15.0))
    b = simulate(mobile(seed=5, sigma_db=2.0, duration_s=15.0))
    np.testing.assert_array_equal(a.poses, b.poses)


def test_a_beacon_that_never_gets_a_fix_does_not_stall_the_others() -> None:
    # "ghost" is heard once, so it never has a fix; after the grace period the drone
    # plans with the others (it would otherwise arc on the spot for good) — orbiting
    # their centre, since it cannot count as certain while a beacon is unplaced — and
    # the ghost is reported without a position.
    sc = static(10, 1)
    core = DroneCore(sc)
    core.command("start")
    d = sc.drone
    car = Unicycle(Pose(0.0, 0.0, d.altitude_m, d.heading_rad), d.v_max, d.u_max, d.w_max,
                   d.z_min_m, d.z_max_m)  # fmt: skip
    model = RadioModel.from_config(sc.radio)
    core.observe("ghost", -60.0, 0.0)
    for k in range(400):
        t = 0.1 * k
        p = car.pose
        for b in sc.beacons:
            x, y = b.position
            core.observe(b.id, model.rssi_dbm(math.hypot(p.x - x, p.y - y, p.z)), t)
        decision = core.step(t, p)
        car.apply(car.limit(decision.command), 0.1)
    truth = smallest_enclosing_circle([b.position for b in sc.beacons])
    assert decision.center is not None
    assert math.dist(decision.center, (truth.x, truth.y)) < 0.05
    assert math.dist(car.pose.xy(), (truth.x, truth.y)) < 0.8 * truth.r + 1.0
    assert math.dist(car.pose.xy(), (0.0, 0.0)) > 3.0
    assert decision.mode == Mode.NAVIGATING
    ghost = [e for e in decision.estimates if e.beacon == "ghost"]
    assert ghost and ghost[0].position is None
