"""``python -m groundstation simulate``: a whole mission in one process, deterministic.

The beacons (``beacon.motion`` + ``beacon.rssi_source.SimulatedRssi``, each with its
seeded channel, ``shared.channel``) produce RSSI at
``[radio] rate_hz`` from the drone's TRUE pose; the :class:`drone.core.DroneCore` gets
only ``(beacon id, rssi, time)`` and its own pose, and the unicycle flies its command for
``dt_s``. Time is counted in integer nanoseconds so that the schedule of samples and
steps never drifts. The run stops when the goal is reached (a static group: stopped
over the centre and at the altitude of eq. 2) or at ``duration_s``.

Result: ``time_to_converge_s`` is the time the strategy stopped the horizontal motion
over the centre (the paper's measure), ``converged`` that it also reached the altitude.
A mobile group has no goal to reach: the run lasts ``duration_s`` and succeeds then.
``time_to_coverage_s`` is judged from the true trajectory
(:func:`shared.coverage.time_to_coverage`), ``confidence`` is the last step's claim.
With ``record_readings`` the run also keeps every reading the drone got
(:attr:`SimulationRun.readings`).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from beacon.motion import Motion, motion_for
from beacon.rssi_source import SimulatedRssi
from drone.core import Decision, DroneCore, Mode
from drone.safety import fence_of, limit_command, limits_of
from drone.vehicle import Pose, Unicycle, VehicleCommand
from shared.coverage import motion_figures, time_to_coverage, view_figures
from shared.exits import EXIT_GOAL_FAILED, EXIT_OK
from shared.result import MissionResult, mission_result, result_json
from shared.scenario import Scenario, load_scenario

_NS = 1_000_000_000

Progress = Callable[[float, float], None]
"""Called now and then with (mission time, duration), both in seconds."""


@dataclass(frozen=True)
class SimulationRun:
    """The record of one simulated mission (one row per control step)."""

    scenario: str
    strategy: str
    mobile: bool
    beacon_ids: tuple[str, ...]
    times: np.ndarray
    """(n,) mission time of each step (s)."""
    poses: np.ndarray
    """(n, 4) the drone's true x, y, z, heading at each step."""
    commands: np.ndarray
    """(n, 3) u, v, w flown after each step (after the vehicle's limits)."""
    modes: tuple[str, ...]
    farthest: tuple[str | None, ...]
    max_range: np.ndarray
    """(n,) the core's largest filtered range (NaN before any)."""
    targets: np.ndarray
    """(n, m, 2) true target positions at each step."""
    confidence: np.ndarray
    """(n,) the strategy's claimed probability that every target is in view (NaN: none)."""
    result: MissionResult
    stop_time_s: float | None
    goal_reached: bool
    dropped: dict[str, int] = field(default_factory=dict)
    last_decision: Decision | None = None
    """The core's decision at the last step (its estimates and beliefs)."""
    readings: np.ndarray | None = None
    """With ``record_readings``: (k, 6) t, beacon index, drone x, y, z, rssi of every
    reading handed to the core (the drone's true position when it was taken)."""

    @property
    def exit_code(self) -> int:
        ok = self.goal_reached or (self.mobile and self.modes[-1] == Mode.FOLLOWING)
        return EXIT_OK if ok else EXIT_GOAL_FAILED


class _Beacons:
    """The simulated beacons: each sample of the radio rate, heard where the drone is at
    that instant, goes to the core (and to ``readings`` when recorded)."""

    def __init__(
        self, scenario: Scenario, motions: Sequence[Motion], core: DroneCore, vehicle: Unicycle
    ) -> None:
        self.at = vehicle.pose.xyz()
        seed = scenario.mission.seed
        self.sources = [
            SimulatedRssi.for_beacon(scenario.radio, seed, i, m, lambda: self.at)
            for i, m in enumerate(motions)
        ]
        self.ids = scenario.beacon_ids()
        self.core = core
        self.rate = scenario.radio.rate_hz
        self.next = 0
        self.readings: list[tuple[float, ...]] | None = None

    def until(
        self, limit_ns: int, vehicle: Unicycle, flown: VehicleCommand | None, t_ns: int
    ) -> None:
        """Every sample due up to ``limit_ns``, heard along ``flown`` from ``t_ns`` (None:
        where the vehicle is)."""
        while (s_ns := round(self.next * _NS / self.rate)) <= limit_ns:
            pose = vehicle.pose if flown is None else vehicle.predict(flown, (s_ns - t_ns) / _NS)
            self.at = pose.xyz()
            t = s_ns / _NS
            for k, (ident, source) in enumerate(zip(self.ids, self.sources, strict=True)):
                rssi = source.read(t)
                if rssi is not None:
                    self.core.observe(ident, rssi, t)
                    if self.readings is not None:
                        self.readings.append((t, k, *self.at, rssi))
            self.next += 1


def simulate(
    scenario: Scenario,
    strategy: str | None = None,
    progress: Progress | None = None,
    core_factory: Callable[[Scenario, str | None], DroneCore] = DroneCore,
    record_readings: bool = False,
    to_end: bool = False,
) -> SimulationRun:
    """Simulate ``scenario`` (``strategy`` overrides ``[drone] strategy``); with
    ``to_end`` the run lasts ``duration_s`` even once the goal is reached (the drone
    hovers on, still listening)."""
    core = core_factory(scenario, strategy)
    core.command("start")
    vehicle = Unicycle.for_drone(scenario.drone)
    motions = [motion_for(b) for b in scenario.beacons]
    beacons = _Beacons(scenario, motions, core, vehicle)
    beacons.readings = [] if record_readings else None
    fence = fence_of(scenario.geofence)
    limits = limits_of(scenario.drone)

    dt_ns = round(scenario.mission.dt_s * _NS)
    dt_s = dt_ns / _NS
    n_steps = math.floor(scenario.mission.duration_s * _NS / dt_ns + 1e-9)
    duration = scenario.mission.duration_s
    every = max(1, n_steps // 100)

    rows: list[tuple[float, Pose, Decision, tuple[float, float, float]]] = []
    stop_time: float | None = None
    beacons.until(0, vehicle, None, 0)
    for i in range(n_steps + 1):
        t_ns = i * dt_ns
        t = t_ns / _NS
        pose = vehicle.pose
        decision = core.step(t, pose)
        # The same last gate as the drone node: geofence and altitude limits.
        safe = limit_command(decision.command, pose, dt_s, limits, fence)
        flown = vehicle.limit(safe)
        rows.append((t, pose, decision, (flown.u, flown.v, flown.w)))
        if decision.stopped and stop_time is None:
            stop_time = t
        if progress is not None and i % every == 0:
            progress(t, duration)
        if (decision.goal_reached and not core.mobile and not to_end) or i == n_steps:
            break
        beacons.until(t_ns + dt_ns, vehicle, flown, t_ns)
        vehicle.apply(flown, dt_s)

    run = _record(scenario, core, rows, motions, stop_time)
    if beacons.readings is None:
        return run
    return replace(run, readings=np.array(beacons.readings, dtype=np.float64).reshape(-1, 6))


def _record(
    scenario: Scenario,
    core: DroneCore,
    rows: list[tuple[float, Pose, Decision, tuple[float, float, float]]],
    motions: Sequence[Motion],
    stop_time: float | None,
) -> SimulationRun:
    times = np.array([r[0] for r in rows])
    poses = np.array([(p.x, p.y, p.z, p.heading) for _, p, _, _ in rows])
    decisions = [r[2] for r in rows]
    targets = np.array([[m.position(float(t)) for m in motions] for t in times])
    final = rows[-1]
    goal = final[2].goal_reached
    fov = scenario.drone.camera_fov_rad
    result = mission_result(
        converged=goal,
        time_to_converge_s=stop_time if goal else None,
        final_time_s=final[0],
        final_position=final[1].xyz(),
        final_targets=[(float(x), float(y)) for x, y in targets[-1]],
        camera_fov_rad=fov,
        strategy=core.strategy_name,
        time_to_coverage_s=time_to_coverage(times, poses[:, :3], targets, fov),
        view=view_figures(poses[:, :3], targets, fov),
        motion=motion_figures(times, targets, [str(d.mode) for d in decisions]),
        confidence=final[2].confidence,
    )
    return SimulationRun(
        scenario=scenario.mission.name,
        strategy=core.strategy_name,
        mobile=core.mobile,
        beacon_ids=scenario.beacon_ids(),
        times=times,
        poses=poses,
        commands=np.array([r[3] for r in rows]),
        modes=tuple(str(d.mode) for d in decisions),
        farthest=tuple(d.farthest for d in decisions),
        max_range=np.array(
            [math.nan if d.max_range_m is None else d.max_range_m for d in decisions]
        ),
        targets=targets,
        confidence=np.array(
            [math.nan if d.confidence is None else d.confidence for d in decisions]
        ),
        result=result,
        stop_time_s=stop_time,
        goal_reached=goal,
        dropped=dict(core.dropped),
        last_decision=final[2],
    )


def summary(run: SimulationRun) -> str:
    """A few readable lines about ``run``."""
    r = run.result
    x, y, z = r.final_position
    cx, cy = r.optimal_center
    lines = [
        f"mission {run.scenario}: {len(run.beacon_ids)} targets, strategy {run.strategy}"
        + (" (mobile group: follow mode)" if run.mobile else ""),
        (
            # A group declared moving that is found standing ends hovering converged.
            f"  followed the group for {r.final_time_s:.1f} s (mode {run.modes[-1]})"
            if run.mobile and not r.converged
            else f"  goal reached: {'yes' if r.converged else 'no'}"
            + (f", stopped at {run.stop_time_s:.1f} s" if run.stop_time_s is not None else "")
            + f", ended at {r.final_time_s:.1f} s in mode {run.modes[-1]}"
        ),
        f"  drone at ({x:.2f}, {y:.2f}, {z:.2f}) m;"
        f" largest distance to a target {r.radius_m:.3f} m",
        f"  optimum (Welzl): centre ({cx:.2f}, {cy:.2f}), radius {r.optimal_radius_m:.3f} m;"
        f" ratio {_ratio(r.ratio)}; all targets in view: {'yes' if r.covered else 'no'}",
    ]
    if run.dropped:
        lines.append(f"  dropped inputs: {dict(sorted(run.dropped.items()))}")
    return "\n".join(lines)


def run_simulate(
    scenario_path: str | Path,
    strategy: str | None = None,
    seed: int | None = None,
    json_only: bool = False,
) -> int:
    """The ``simulate`` subcommand; RangecoverError (bad input) propagates to the CLI."""
    scenario = load_scenario(scenario_path, seed)
    return run_simulate_scenario(scenario, strategy, json_only)


def run_simulate_scenario(
    scenario: Scenario, strategy: str | None = None, json_only: bool = False
) -> int:
    """``simulate`` of a scenario already loaded (e.g. from a recording's attachment)."""
    bar = None
    progress: Progress | None = None
    if not json_only and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=scenario.mission.duration_s, unit="s", file=sys.stderr, leave=False)

        def progress(t: float, duration: float) -> None:
            assert bar is not None
            bar.n = round(t, 1)
            bar.refresh()

    try:
        run = simulate(scenario, strategy, progress)
    finally:
        if bar is not None:
            bar.close()
    if json_only:
        print(result_json(run.result))
    else:
        print(summary(run))
    return run.exit_code


def _ratio(ratio: float | None) -> str:
    return "n/a (the targets coincide)" if ratio is None else f"{ratio:.4f}"
