"""The drone process: :class:`drone.core.DroneCore` wired to Zenoh and a vehicle.

Inputs, none of them worked on in a Zenoh callback:

- RSSI on ``beacon/*/rssi``: a bounded FIFO channel, emptied by an *intake* thread that
  only notes the receipt time and the publishing session and queues the raw bytes on a
  :class:`drone.intake.RssiIntake`; each control tick takes from it the checked samples
  due and folds them into the core. What is checked, and the membership rule (a beacon
  belongs to the group exactly while its liveliness token is alive, at most
  ``max_beacons``), are the intake's (drone/intake.py). A tick that wakes more than half a
  period late folds only the newest sample of each beacon (``rssi/superseded``): an
  overloaded drone stays on time.
- Liveliness of the beacons (``alive/beacon/*``, with history): a token makes its beacon
  a member; one that goes away makes the core forget that beacon at the next tick
  (within one ``dt_s``).
- Commands on ``drone/<id>/cmd``: a queryable whose queries a command thread answers at
  once (also before the mission epoch), :class:`drone.command_server.CommandServer`.

Outputs every tick (``dt_s`` of mission time, on a deadline loop): ``DroneState``,
``DroneEstimate`` and, in simulation, the true pose on ``truth/drone/<id>``. The drone
never subscribes to the beacons' truth. The three are zenoh-ext advanced publishers that
keep the last ``CACHE_WALL_S`` in a cache of at most ``CACHE_BUDGET_BYTES`` each
(shared.cached) and send a heartbeat, so that a recorder cut off by a backhaul outage
fetches what it missed when the link returns.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import Counter
from typing import Any

import zenoh

from drone.command_server import CommandServer
from drone.core import COORD_MAX_M, Decision, DroneCore, Mode
from drone.intake import Raw, RssiIntake
from drone.resume import resume_pose
from drone.safety import fence_of, limit_command, limits_of
from drone.vehicle import Pose, Unicycle, VehicleCommand
from drone.vehicles import LinkWatch, SimulatedVehicle, Vehicle
from shared.cached import CachedPublisher, full_depth
from shared.clock import NS_PER_S, DeadlineLoop, MissionClock, percentile_us
from shared.drops import DropLog
from shared.keys import (
    alive,
    alive_of_key,
    all_alive_role,
    all_beacon_rssi,
    drone_cmd,
    drone_estimate,
    drone_state,
    rssi_key_reader,
    truth_drone,
)
from shared.lifecycle import Workers
from shared.messages import DroneEstimate, DroneState, Truth, encode
from shared.scenario import Scenario
from shared.session import undeclared

_log = logging.getLogger("rangecover.drone")

RSSI_CHANNEL_CAPACITY = 1 << 11
"""Samples Zenoh's RSSI channel holds before its receiving thread waits. Each holds a
share of Zenoh's receive buffers (under a stranger's flood 65 536 held 0.9 GB, in a drone
slowed by tracemalloc): the channel is short, emptied in bursts (``_take_rssi``)."""
WAKE_AFTER_SHARE = 0.25
WAKE_AFTER_MAX_NS = 5_000_000
"""The control tick wakes min(¼ period, 5 ms) of wall time after its instant."""
BEACONS_POSE_SD_M = 0.05
"""The simulated drone as beacon processes hear it: at its published truth, interpolated
at a reading's time where the pose of that time comes within the beacon's wait (exact),
else carried forward from the two newest samples (beacon.node.DronePose), off wherever
the drone's ticks come late: all readings carried forward, fig5 at time scale 10 on 2
cores was 0.02-0.12 dB off at the 90th percentile (0.01-0.07 m at 5 m), 0.2-0.5 dB at
the 99th (two runs). The motion detector counts it as the vehicle's position error."""
CACHE_WALL_S = 60.0
"""How much of its own output (state, estimate, truth) the drone keeps for a recorder
that was cut off, in wall seconds: a backhaul outage up to this long loses nothing while
the output fits :data:`CACHE_BUDGET_BYTES`."""
CACHE_BUDGET_BYTES = 32 << 20
"""The most each of the three cached publishers keeps. A state (≈ 0.7 KB) or a truth
(≈ 0.1 KB) keeps its full ``CACHE_WALL_S`` at any time scale up to 40; an estimate grows
by ≈ 193 bytes per member beacon, so the cache keeps the full 60 s at time scale 10 up
to about 20 beacons, 5 s with 200 and 0.6 s with 2 000 (``max_beacons``)."""


class DroneNode:
    """One drone on a Zenoh session; ``run(stop)`` until ``stop`` is set."""

    def __init__(
        self,
        session: zenoh.Session,
        scenario: Scenario,
        clock: MissionClock,
        *,
        strategy: str | None = None,
        publish_truth: bool = True,
        autostart: bool = False,
        stale_limit_s: float | None = None,
        initial_pose: Pose | None = None,
        vehicle: Vehicle | None = None,
    ) -> None:
        self.session = session
        self.scenario = scenario
        self.clock = clock
        self.mission = scenario.mission.name
        self.ident = scenario.drone.id
        self.publish_truth = publish_truth
        d = scenario.drone
        self.vehicle = vehicle or SimulatedVehicle(
            Unicycle.for_drone(d, initial_pose), 2 * scenario.mission.dt_s, BEACONS_POSE_SD_M
        )
        v = self.vehicle
        self.core = DroneCore(
            scenario,
            strategy,
            v.altitude_tol_m,
            v.cover_margin_m,
            v.position_tol_m,
            v.position_sd_m,
        )
        if autostart:
            self.core.command("start")
        self.link_watch = LinkWatch()
        self.period_ns = round(scenario.mission.dt_s * NS_PER_S)
        self._drops = DropLog(_log)
        self.dropped: Counter[str] = self._drops.counts
        self.intake = RssiIntake(
            rssi_key_reader(self.mission),
            self._drops,
            max_beacons=d.max_beacons,
            rate_hz=scenario.radio.rate_hz,
            time_scale=clock.time_scale,
        )
        self.stats = self.intake.stats
        self.loop: DeadlineLoop | None = None
        self._core_lock = threading.Lock()
        self._seq = 0
        if stale_limit_s is None:
            stale_limit_s = scenario.safety.stale_limit_s
        self.stale_limit_ns = round(stale_limit_s * NS_PER_S)
        self.fence = fence_of(scenario.geofence)
        self.limits = limits_of(scenario.drone)
        self.newest_rssi_ns: int | None = None
        """Stamp of the newest sample folded into the core (mission ns)."""
        self.failure: str | None = None
        """Set by ``run`` when a worker thread died (the process must exit non-zero)."""
        self._pubs: dict[str, CachedPublisher] = {}
        self._commands = CommandServer(self.core, self._core_lock)

    def _cached_publisher(self, key: str) -> CachedPublisher:
        """A publisher that keeps its last ``CACHE_WALL_S`` of samples, at most
        ``CACHE_BUDGET_BYTES``, and sends a heartbeat: a recorder cut off (backhaul down)
        sees the gap in the sequence and fetches what it missed from this cache when the
        link returns (shared.cached)."""
        per_s = self.clock.time_scale / self.scenario.mission.dt_s
        return CachedPublisher(
            self.session,
            key,
            depth=full_depth(CACHE_WALL_S, per_s),
            budget_bytes=CACHE_BUDGET_BYTES,
            express=True,
        )

    # -- the main loop -------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """Fly until ``stop`` is set, or until a worker thread dies (``failure`` then
        says which: the caller exits non-zero)."""
        session = self.session
        with contextlib.ExitStack() as stack:
            pubs = [
                stack.enter_context(undeclared(self._cached_publisher(key)))
                for key in (
                    drone_state(self.mission, self.ident),
                    drone_estimate(self.mission, self.ident),
                    truth_drone(self.mission, self.ident),
                )
            ]
            self._pubs = dict(zip(("state", "estimate", "truth"), pubs, strict=True))
            workers = Workers(stop, _log)
            stack.callback(workers.join)  # after the channels below close
            rssi = stack.enter_context(
                undeclared(
                    session.declare_subscriber(
                        all_beacon_rssi(self.mission),
                        zenoh.handlers.FifoChannel(RSSI_CHANNEL_CAPACITY),
                    )
                )
            )
            live = stack.enter_context(
                undeclared(
                    session.liveliness().declare_subscriber(
                        all_alive_role(self.mission, "beacon"),
                        zenoh.handlers.FifoChannel(4096),
                        history=True,
                    )
                )
            )
            cmd = stack.enter_context(
                undeclared(
                    session.declare_queryable(
                        drone_cmd(self.mission, self.ident), zenoh.handlers.FifoChannel(256)
                    )
                )
            )
            workers.start("drone-intake", self._take_rssi, rssi.handler)
            workers.start("drone-cmd", self._commands.serve, cmd.handler)
            stack.enter_context(
                undeclared(
                    session.liveliness().declare_token(alive(self.mission, "drone", self.ident))
                )
            )
            self._fly(stop, live, *pubs)
            self.failure = workers.failure

    def _fly(
        self,
        stop: threading.Event,
        live: zenoh.Subscriber[Any],
        pub_state: CachedPublisher,
        pub_estimate: CachedPublisher,
        pub_truth: CachedPublisher,
    ) -> None:
        # Wake a little after each tick's instant, so that the beacons' readings of
        # that instant (same grid) are in, as in one process (simulate).
        wall_period_ns = self.period_ns / self.clock.time_scale
        wake_after = round(min(wall_period_ns * WAKE_AFTER_SHARE, WAKE_AFTER_MAX_NS))
        self.loop = DeadlineLoop(self.clock, self.period_ns, stop, wake_after_ns=wake_after)
        # The geofence and altitude limits (drone.safety) are checked over two periods,
        # and a command is flown for at most that long (fly_checked): a late tick flies
        # it for up to two periods; after a longer stall the vehicle has held, and the
        # tick plans afresh from where it is.
        horizon_s = 2 * self.period_ns / NS_PER_S
        coalesce_after_ns = wall_period_ns / 2
        streamed = self.publish_truth and self.vehicle.stream_truth(
            lambda t_ns, pose: pub_truth.put(encode(_truth(self.ident, t_ns, pose))),
            self.period_ns,
        )
        stalls = 0
        ahead_ns: int | None = None  # the stamp of the truth published ahead, if any
        try:
            for tick in self.loop:
                pose = self.vehicle.pose_at(tick.t_ns)
                if self.vehicle.stalls != stalls:
                    self.dropped["tick/stall"] += self.vehicle.stalls - stalls
                    stalls = self.vehicle.stalls
                if self.publish_truth and not streamed and tick.t_ns != ahead_ns:
                    self._put_truth(pub_truth, tick.t_ns, self.vehicle.truth_at(tick.t_ns))
                with self._core_lock:
                    self.link_watch.update(self.vehicle.link_ok(tick.t_ns), tick.t_ns, self.core)
                self._take_liveliness(live)
                self._fold_rssi(tick.t_ns, coalesce=tick.late_ns > coalesce_after_ns)
                with self._core_lock:
                    decision = self.core.step(tick.t_ns / NS_PER_S, pose)
                wanted = self._unless_stale(tick.t_ns, decision.command)
                safe = limit_command(wanted, pose, horizon_s, self.limits, self.fence)
                flown = self.vehicle.limit(safe)
                state, estimate = self._messages(tick.t_ns, pose, flown, decision)
                pub_state.put(encode(state))
                pub_estimate.put(encode(estimate))
                self.vehicle.fly(tick.t_ns, flown, decision.mode)
                if self.publish_truth and not streamed:
                    # The next tick's pose, known once its command is given: the simulated
                    # beacons make their readings of that tick at it, exact and in time
                    # to be folded in at that tick (the wake_after above).
                    ahead_ns = tick.t_ns + self.period_ns
                    if not self._put_truth(pub_truth, ahead_ns, self.vehicle.truth_ahead(ahead_ns)):
                        ahead_ns = None
        finally:
            if streamed:
                self.vehicle.stream_truth(None, 0)

    def _put_truth(self, pub: CachedPublisher, t_ns: int, pose: Pose | None) -> bool:
        """Publish the vehicle's true ``pose`` of ``t_ns``; False where there is none."""
        if pose is None:
            return False
        pub.put(encode(_truth(self.ident, t_ns, pose)))
        return True

    # -- inputs --------------------------------------------------------------------------
    def _take_rssi(self, handler: Any) -> None:
        """Intake thread: note the receipt time and the publisher, copy the bytes out,
        queue them. The channel is emptied in bursts (``try_recv`` while samples wait):
        a sample in it holds a share of Zenoh's receive buffers (≈ 14 KB under a flood
        of small samples), so it must stay short."""
        now_ns, intake = self.clock.now_ns, self.intake
        while True:
            try:
                sample = handler.recv()
                while sample is not None:
                    payload = sample.payload
                    if intake.fits(len(payload)):
                        stamp = sample.timestamp
                        delay = source = None
                        if stamp is not None:
                            delay = time.time_ns() - stamp.get_time_as_ntp64().as_nanos()
                            source = str(stamp.get_id())
                        key = str(sample.key_expr)
                        intake.push(Raw(key, payload.to_bytes(), now_ns(), delay, source))
                    sample = handler.try_recv()
            except zenoh.ZError:
                return  # undeclared and empty

    def _take_liveliness(self, live: zenoh.Subscriber[Any]) -> None:
        while (sample := live.try_recv()) is not None:
            who = alive_of_key(self.mission, str(sample.key_expr))
            if who is None:
                continue
            beacon = who[1]
            if sample.kind == zenoh.SampleKind.PUT:
                self.intake.admit(beacon)
            elif self.intake.leave(beacon):
                with self._core_lock:
                    self.core.forget(beacon)

    def _fold_rssi(self, t_ns: int, coalesce: bool = False) -> None:
        """Fold the intake's samples due at ``t_ns`` into the core."""
        due = self.intake.take(t_ns, coalesce)
        with self._core_lock:
            observe = self.core.observe
            for beacon, sample in due:
                if observe(beacon, sample.rssi_dbm, sample.stamp_ns / NS_PER_S):
                    top = self.newest_rssi_ns
                    if top is None or sample.stamp_ns > top:
                        self.newest_rssi_ns = sample.stamp_ns

    def stale(self, t_ns: int) -> bool:
        """True when the newest RSSI folded in is older than the stale limit at ``t_ns``
        (or there is none yet)."""
        newest = self.newest_rssi_ns
        return newest is None or t_ns - newest > self.stale_limit_ns

    def _unless_stale(self, t_ns: int, command: VehicleCommand) -> VehicleCommand:
        """``command`` without its horizontal part while the RSSI is stale (link cut):
        the drone holds its position, climbs or lands, and goes on when fresh RSSI is in."""
        if not self.stale(t_ns) or (command.u == 0.0 and command.v == 0.0):
            return command
        self.dropped["tick/stale"] += 1
        return VehicleCommand(0.0, 0.0, command.w)

    # -- outputs -------------------------------------------------------------------------
    def _messages(
        self, t_ns: int, pose: Pose, flown: VehicleCommand, decision: Decision
    ) -> tuple[DroneState, DroneEstimate]:
        seq = self._seq
        self._seq += 1
        dropped = self._dropped_counts()
        max_range = decision.max_range_m
        state = DroneState(
            drone=self.ident,
            seq=seq,
            stamp_ns=t_ns,
            position=pose.xyz(),
            heading_rad=pose.heading,
            speed_mps=flown.v,
            mode=str(decision.mode),
            farthest=decision.farthest,
            max_range_m=None if max_range is None else min(max_range, COORD_MAX_M),
            beacons=len(decision.estimates),
            goal_reached=decision.goal_reached,
            dropped=dropped,
            confidence=decision.confidence,
        )
        estimate = DroneEstimate(
            drone=self.ident,
            seq=seq,
            stamp_ns=t_ns,
            beacons=decision.estimates,
            center=decision.center,
            radius_m=None if decision.radius_m is None else min(decision.radius_m, COORD_MAX_M),
            confidence=decision.confidence,
        )
        return state, estimate

    def summary(self) -> dict[str, object]:
        stats = self.stats
        return {
            "mode": str(self.core.mode),
            "received": stats.received,
            "beacons": len(self.intake.members),
            "beacons_admitted": self.intake.admitted,
            "beacons_refused": self.intake.refused,
            "delay_p50_us": percentile_us(stats.delays_ns, 50),
            "delay_p99_us": percentile_us(stats.delays_ns, 99),
            "age_p50_us": percentile_us(stats.age_ns, 50),
            "age_p99_us": percentile_us(stats.age_ns, 99),
            "loop": None if self.loop is None else self.loop.stats.summary(),
            "cache_depth": {k: p.depth for k, p in self._pubs.items()},
            "cache_resized": sum(p.resized for p in self._pubs.values()),
            "dropped": dict(sorted(self._dropped_counts().items())),
        }

    def _dropped_counts(self) -> dict[str, int]:
        """Every drop so far by reason: the intake's, the queue's overflow, the command
        handler's and the core's (one count per reason, summed where two count it)."""
        dropped = self.intake.counts()
        with self._core_lock:
            dropped.update(self._commands.dropped)
            dropped.update(self.core.dropped)
        return dict(dropped)


def _truth(ident: str, t_ns: int, pose: Pose) -> Truth:
    return Truth(id=ident, stamp_ns=t_ns, position=pose.xyz(), heading_rad=pose.heading)


__all__ = ["DroneNode", "Mode", "resume_pose"]
