"""On the field radio the drone claims only what its own estimates support: a converged
drone holds every target's 95 % region in its footprint, its claimed regions hold the
true targets, and a claim of near certainty is never made with a target out of view."""

from __future__ import annotations

import math
from dataclasses import replace

import msgspec
import numpy as np
import pytest

from drone.core import Decision, DroneCore, Mode
from drone.strategies.coverage import K95
from drone.vehicle import Pose
from groundstation.experiments.channel_runs import ChannelTask, channel_scenario
from groundstation.simulate import simulate
from shared.coverage import in_view
from shared.scenario import Scenario, load_scenario

pytestmark = pytest.mark.pure


def field(seed: int, duration_s: float = 300.0) -> Scenario:
    sc = load_scenario("scenarios/fig5_field.toml", seed)
    return replace(sc, mission=msgspec.structs.replace(sc.mission, duration_s=duration_s))


class Watched(DroneCore):
    """The core of a simulated mission, keeping every decision and pose."""

    def __init__(self, scenario: Scenario, strategy: str | None = None) -> None:
        super().__init__(scenario, strategy)
        self.seen: list[tuple[float, float, float, Decision]] = []

    def step(self, t_s: float, pose: Pose) -> Decision:
        decision = super().step(t_s, pose)
        self.seen.append((pose.x, pose.y, pose.z, decision))
        return decision


def _reach(decision: Decision, x: float, y: float) -> float:
    """The farthest point of any claimed 95 % region from (x, y)."""
    far = 0.0
    for b, belief in decision.beliefs.items():
        p = decision.positions.get(b)
        if p is None:
            return math.inf
        sxx, sxy, syy = belief.covariance
        lam = 0.5 * (sxx + syy) + math.sqrt(max(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))
        far = max(far, math.dist(p, (x, y)) + K95 * math.sqrt(lam))
    return far


@pytest.mark.parametrize("seed", [1, 3])
def test_converged_means_every_claimed_region_in_view_and_the_claims_hold(seed: int) -> None:
    sc = field(seed)
    cores: list[Watched] = []

    def factory(scenario: Scenario, strategy: str | None) -> DroneCore:
        cores.append(Watched(scenario, strategy))
        return cores[0]

    run = simulate(sc, core_factory=factory)
    core = cores[0]
    half = math.tan(0.5 * sc.drone.camera_fov_rad)
    hovering = [(x, y, z, d) for x, y, z, d in core.seen if d.mode == Mode.HOVERING]
    assert bool(hovering) == run.goal_reached
    for x, y, z, d in hovering:
        # converged: the footprint it hovers with holds every region it claims (1 cm:
        # the altitude tolerance of the vertical phase)
        assert _reach(d, x, y) <= z * half + 0.01
    # the claimed confidence is about the footprint the drone has: at the steps it
    # claims more than 95 % that every target is in view, truth agrees at least as often
    claims = np.array([d.confidence is not None and d.confidence > 0.95 for *_, d in core.seen])
    truly = in_view(run.poses[:, :3], run.targets, sc.drone.camera_fov_rad)
    assert len(claims) == len(truly)
    if claims.any():
        assert truly[claims].mean() >= 0.95
    # the claimed 95 % regions hold the true targets (most of the time: 95 % claimed)
    last = core.seen[-1][3]
    truth = {b.id: np.asarray(b.position) for b in sc.beacons}
    inside = []
    for b, belief in last.beliefs.items():
        p = last.positions.get(b)
        if p is None:
            continue
        sxx, sxy, syy = belief.covariance
        cov = np.array([[sxx, sxy], [sxy, syy]])
        gap = truth[b] - np.asarray(p)
        inside.append(float(gap @ np.linalg.solve(cov, gap)) <= K95 * K95)
    assert len(inside) == len(sc.beacons)
    assert sum(inside) >= 8  # of 10 claimed at 95 % each


@pytest.mark.parametrize("seed", [2, 10])
def test_a_drone_that_cannot_certify_holds_where_every_target_is_most_likely_in_view(
    seed: int,
) -> None:
    # The hard channel (σ 6 dB over 10 m, p_t offsets ±4 dB), m = 10: the regions stay
    # wider than the footprint at z_max and the drone ends CRUISING there. Held over the
    # centre of its fixes, these two runs ended with a target out of view (farthest true
    # target 7.13 / 5.88 × r away, footprint 6.97 / 5.09 × r; confidence 0.002 / 0.008);
    # held where its confidence is highest (0.019 / 0.16 there), every target is in view.
    run = simulate(channel_scenario(ChannelTask("pursuit", 10, seed, "hard")))
    assert run.modes[-1] == Mode.CRUISING.value and not run.goal_reached
    assert run.result.covered
    assert run.confidence[-1] < 0.5
