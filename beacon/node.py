"""The beacon process: one or many targets publishing RSSI samples over Zenoh.

Every hosted beacon has a liveliness token ``alive/beacon/<id>`` and, each
``1 / rate_hz`` of mission time (one deadline loop for all the beacons of the process),
publishes an :class:`~shared.messages.RssiSample` on ``beacon/<id>/rssi`` with a seq
number that grows by one per sample. Where the RSSI comes from is the source's
business (:mod:`beacon.rssi_source`):

- ``sim``: the radio model of eq. (4) from the distance between the beacon's true
  position (its motion) and the drone's true pose at the tick, taken from
  ``truth/drone/<id>``: the reading of a tick is made once the drone's pose of that time
  is heard (:class:`DronePose`; the simulated drone publishes it at the end of the tick
  before, so usually at once). Each beacon also publishes
  its own truth on ``truth/beacon/<id>``: every tick when it moves, once a second when
  it is static. No sample is sent before the first drone pose, nor while the newest is
  more than :data:`MAX_EXTRAPOLATION_NS` older than the reading (a stalled link): such
  a reading would be of a place the drone has left.
- a line source (``--rssi-from FILE|-``): readings from a real radio driver, every
  reading due at a tick published (stamped with the line's stamp, or the tick's).

Publishers use ``CongestionControl.BLOCK`` (the default DROP delivered 15 % of a
flat-out stream, measured on loopback); they are not ``express``, so that the burst of
one tick goes out in batches. They are cached publishers (shared.cached), as the drone's
are: each keeps its last ``CACHE_WALL_S`` of samples, the process's publishers together
at most ``CACHE_BUDGET_BYTES``, so that a recorder cut off by a backhaul outage fetches
the RSSI and truth it missed once the link is back. Each RSSI and truth sample carries a
Zenoh timestamp of when it was put (its ``stamp_ns`` is the time its reading is for: the tick).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections import deque
from dataclasses import dataclass

import zenoh

from beacon.line_source import LineRssiSource
from beacon.motion import Motion, Static, motion_for
from beacon.rssi_source import RssiSource, SimulatedRssi
from shared.cached import CachedPublisher, full_depth
from shared.clock import FUTURE_LIMIT_NS, NS_PER_S, DeadlineLoop, MissionClock
from shared.errors import MessageError
from shared.keys import alive, beacon_rssi, truth_beacon, truth_drone
from shared.messages import RssiSample, Truth, decode, encode
from shared.scenario import Scenario
from shared.session import undeclared

_log = logging.getLogger("rangecover.beacon")

MAX_EXTRAPOLATION_NS = 500_000_000
"""The oldest drone pose (mission ns before a reading) a simulated reading is made from,
carried forward at its velocity."""
POSE_WAIT_SHARE = 0.8
"""A simulated reading waits for the drone's pose of its time at most this share of the
scenario's ``safety.stale_limit_s`` (0.8 s by default), so that the wait alone never makes
the drone's RSSI stale: after a stall of s seconds of the drone's ticks its newest reading
is max(wait, s − 0.5 s) old (the fallback carries the pose forward 0.5 s), stale after the
same stall as if every reading were made at its tick (s over 1.5 s by default)."""
POSE_TRAIL = 64
"""Drone truth samples kept (6.4 s of a drone ticking at 10 Hz): the ring channel's
depth too, so that no sample between two ticks is lost."""
CACHE_WALL_S = 60.0
"""How much of its RSSI and truth each beacon keeps for a recorder that was cut off."""
CACHE_BUDGET_BYTES = 64 << 20
"""The most the cached publishers of one process keep, all together (an equal share
each): one beacon keeps its full 60 s at any time scale up to 40; 200 beacons in one
process at time scale 10 keep 4.4 s of RSSI and, static, 44 s of truth (once a
second)."""
EXPRESS = False
"""Let Zenoh batch a tick's burst of samples (one write for many beacons): measured
lower delays than ``express`` with tens of beacons per process (bench zenoh)."""


@dataclass
class HostedBeacon:
    ident: str
    source: RssiSource
    motion: Motion | None
    """The true motion in simulation (its truth is published), else None."""
    rssi: CachedPublisher
    truth: CachedPublisher | None
    truth_every: int = 1
    """Publish the truth every this many ticks (once a second for a static target)."""
    seq: int = 0
    ticks: int = 0


class DronePose:
    """The drone's true pose as its truth samples tell it (the last :data:`POSE_TRAIL`
    of them, from a ring channel emptied once per tick), at the time of a reading.

    A reading of time ``t`` is made once a pose stamped at or after ``t`` is heard: the
    pose at ``t`` is then interpolated between the two samples around it, which is where
    the drone tags the reading (its pose trail interpolates between the same steps).
    Until then the reading waits (:meth:`ready`), at most ``wait_ns``
    (:data:`POSE_WAIT_SHARE`); after that it is made from the newest pose carried
    forward at the velocity between the two newest samples. Every reading made at its
    own tick from poses carried forward, fig5's readings at time scale 10 on 2 cores were
    0.02-0.12 dB off at the 90th percentile, 0.2-0.5 dB at the 99th (the drone's ticks
    come late there), errors correlated in time that a noise-free channel's static fit
    read as a group walking on (4 of 8 runs of ``scenarios/declared_walking.toml`` at
    time scale 10 beside 3 busy processes; 0 of 10 made this way, every reading of the
    10 within 10⁻³ dB of the model at the drone's own pose).

    A pose more than :data:`MAX_EXTRAPOLATION_NS` older than ``t`` is not known (None,
    counted in :attr:`withheld`): behind a relay that stalled for 4.7 s (multi-host
    tests), readings made from the last pose heard were up to 2.2 dB off on a noise-free
    channel (the drone climbed meanwhile), the drone's fits of them 14–28 m uncertain,
    and the mission not over after 130 s instead of about 40 s.
    """

    def __init__(
        self, subscriber: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]], wait_ns: int
    ):
        self._subscriber = subscriber
        self.wait_ns = wait_ns
        self._trail: deque[tuple[int, tuple[float, float, float]]] = deque(maxlen=POSE_TRAIL)
        self.t_ns = 0
        """The time the next readings are for (set by the loop before reading)."""
        self.bad = 0
        """Truth samples dropped: malformed, or stamped over :data:`FUTURE_LIMIT_NS` ahead."""
        self.withheld = 0
        """Readings not made: the newest pose was too old."""
        self._withholding = False

    def refresh(self, now_ns: int) -> None:
        """Take the truth samples heard by the tick ``now_ns``."""
        while (sample := self._subscriber.try_recv()) is not None:
            try:
                truth = decode(Truth, sample.payload.to_bytes())
            except MessageError as exc:
                if self.bad == 0:
                    _log.warning(f"dropped a drone truth sample: {exc}")
                self.bad += 1
                continue
            if len(truth.position) != 3:
                self.bad += 1
                continue
            # One sample stamped far ahead would hide every later true pose (older
            # stamps are skipped) and place every waiting reading at it.
            if truth.stamp_ns - now_ns > FUTURE_LIMIT_NS:
                if self.bad == 0:
                    ahead_s = (truth.stamp_ns - now_ns) / NS_PER_S
                    _log.warning(f"dropped a drone truth sample stamped {ahead_s:.1f} s ahead")
                self.bad += 1
                continue
            x, y, z = truth.position
            if self._trail and truth.stamp_ns <= self._trail[-1][0]:
                continue
            self._trail.append((truth.stamp_ns, (x, y, z)))

    def ready(self, t_ns: int, now_ns: int) -> bool:
        """Whether the reading of ``t_ns`` is to be made at ``now_ns``: a pose of its time
        is heard, or it waited ``wait_ns``."""
        heard = bool(self._trail) and self._trail[-1][0] >= t_ns
        return heard or now_ns - t_ns >= self.wait_ns

    def at(self, t_ns: int) -> tuple[float, float, float] | None:
        if not self._trail:
            return None
        t2, p2 = self._trail[-1]
        if t_ns <= t2:
            return self._between(t_ns)
        if t_ns - t2 > MAX_EXTRAPOLATION_NS:
            if not self._withholding:
                age_s = (t_ns - t2) / NS_PER_S
                _log.warning(f"the drone's pose heard last is {age_s:.1f} s old: no readings")
            self._withholding = True
            self.withheld += 1
            return None
        self._withholding = False
        if len(self._trail) < 2:
            return p2
        t1, p1 = self._trail[-2]
        return _along(p1, p2, (t_ns - t1) / (t2 - t1))

    def _between(self, t_ns: int) -> tuple[float, float, float]:
        """The pose at ``t_ns``, at most the newest sample's time: interpolated between
        the samples around it (the oldest kept, for a time before it)."""
        self._withholding = False
        later = self._trail[-1]
        for earlier in reversed(self._trail):
            if earlier[0] <= t_ns:
                if earlier[0] == later[0]:
                    return earlier[1]
                return _along(earlier[1], later[1], (t_ns - earlier[0]) / (later[0] - earlier[0]))
            later = earlier
        return later[1]

    def __call__(self) -> tuple[float, float, float] | None:
        return self.at(self.t_ns)


def _along(
    p1: tuple[float, float, float], p2: tuple[float, float, float], share: float
) -> tuple[float, float, float]:
    """The point ``share`` of the way from ``p1`` to ``p2`` (beyond it for share > 1)."""
    return (
        p1[0] + (p2[0] - p1[0]) * share,
        p1[1] + (p2[1] - p1[1]) * share,
        p1[2] + (p2[2] - p1[2]) * share,
    )


class BeaconNode:
    """The beacons ``ids`` of ``scenario`` on one session; ``run(stop)`` until stopped."""

    def __init__(
        self,
        session: zenoh.Session,
        scenario: Scenario,
        ids: tuple[str, ...],
        clock: MissionClock,
        sources: dict[str, RssiSource] | None = None,
    ) -> None:
        """``sources`` None: simulated RSSI (and truth); else one source per id."""
        self.session = session
        self.scenario = scenario
        self.ids = ids
        self.clock = clock
        self.mission = scenario.mission.name
        self._sources = sources
        self.loop: DeadlineLoop | None = None
        self._hosted: list[HostedBeacon] = []
        self._drone_pose: DronePose | None = None

    @property
    def published(self) -> int:
        """Samples published, all beacons together."""
        return sum(b.seq for b in self._hosted)

    @property
    def per_beacon(self) -> dict[str, int]:
        """Samples published per beacon that has published any (its next seq)."""
        return {b.ident: b.seq for b in self._hosted if b.seq}

    @property
    def withheld(self) -> int:
        """Simulated readings not made because the drone's pose was too old."""
        return 0 if self._drone_pose is None else self._drone_pose.withheld

    @property
    def bad_poses(self) -> int:
        """Drone truth samples dropped (malformed, or stamped too far ahead)."""
        return 0 if self._drone_pose is None else self._drone_pose.bad

    def run(self, stop: threading.Event) -> None:
        session = self.session
        with contextlib.ExitStack() as stack:
            drone_pose: DronePose | None = None
            if self._sources is None:
                pose_sub = session.declare_subscriber(
                    truth_drone(self.mission, self.scenario.drone.id),
                    zenoh.handlers.RingChannel(POSE_TRAIL),
                )
                wait_s = POSE_WAIT_SHARE * self.scenario.safety.stale_limit_s
                drone_pose = DronePose(
                    stack.enter_context(undeclared(pose_sub)), round(wait_s * NS_PER_S)
                )
                self._drone_pose = drone_pose
            self._hosted = [self._host(stack, ident, drone_pose) for ident in self.ids]
            for ident in self.ids:
                token = session.liveliness().declare_token(alive(self.mission, "beacon", ident))
                stack.enter_context(undeclared(token))
            period_ns = round(NS_PER_S / self.scenario.radio.rate_hz)
            self.loop = DeadlineLoop(self.clock, period_ns, stop)
            waiting: deque[int] = deque()  # readings' times whose drone pose is not heard yet
            for tick in self.loop:
                for beacon in self._hosted:
                    self._publish_truth(beacon, tick.t_ns)
                if drone_pose is None:
                    for beacon in self._hosted:
                        self._read(beacon, tick.t_ns)
                    continue
                drone_pose.refresh(tick.t_ns)
                waiting.append(tick.t_ns)
                while waiting and drone_pose.ready(waiting[0], tick.t_ns):
                    drone_pose.t_ns = waiting.popleft()
                    for beacon in self._hosted:
                        self._read(beacon, drone_pose.t_ns)

    def _host(
        self, stack: contextlib.ExitStack, ident: str, drone_pose: DronePose | None
    ) -> HostedBeacon:
        """Beacon ``ident``'s publishers (undeclared by ``stack``) and RSSI source."""
        rate_hz = self.scenario.radio.rate_hz
        share = CACHE_BUDGET_BYTES // (2 * len(self.ids))

        def cached(key: str, per_mission_s: float) -> CachedPublisher:
            depth = full_depth(CACHE_WALL_S, per_mission_s * self.clock.time_scale)
            pub = CachedPublisher(
                self.session, key, depth=depth, budget_bytes=share, express=EXPRESS
            )
            return stack.enter_context(undeclared(pub))

        rssi_pub = cached(beacon_rssi(self.mission, ident), rate_hz)
        if self._sources is not None:
            return HostedBeacon(ident, self._sources[ident], None, rssi_pub, None)
        assert drone_pose is not None
        index, spec = next((i, b) for i, b in enumerate(self.scenario.beacons) if b.id == ident)
        motion = motion_for(spec)
        source: RssiSource = SimulatedRssi.for_beacon(
            self.scenario.radio, self.scenario.mission.seed, index, motion, drone_pose
        )
        static = isinstance(motion, Static)
        every = max(1, round(rate_hz)) if static else 1
        truth_pub = cached(truth_beacon(self.mission, ident), rate_hz / every)
        return HostedBeacon(ident, source, motion, rssi_pub, truth_pub, every)

    def _publish_truth(self, beacon: HostedBeacon, t_ns: int) -> None:
        """A simulated beacon's truth at tick ``t_ns`` (every ``truth_every`` ticks)."""
        if beacon.motion is not None and beacon.truth is not None:
            if beacon.ticks % beacon.truth_every == 0:
                x, y = beacon.motion.position(t_ns / NS_PER_S)
                truth = encode(Truth(id=beacon.ident, stamp_ns=t_ns, position=(x, y)))
                # Stamped here: a router would stamp it with its own id, and the
                # recorder's advanced subscriber drops what arrives older than the last
                # sample of that id (samples of many beacons interleave there).
                beacon.truth.put(truth, timestamp=self.session.new_timestamp())
            beacon.ticks += 1

    def _read(self, beacon: HostedBeacon, t_ns: int) -> None:
        """The reading of time ``t_ns`` (its stamp), or the line source's readings due by
        then."""
        t_s = t_ns / NS_PER_S
        if isinstance(beacon.source, LineRssiSource):
            for reading in beacon.source.due(t_s):
                stamp = t_ns if reading.stamp_ns is None else reading.stamp_ns
                self._put(beacon, stamp, reading.rssi_dbm)
            return
        rssi = beacon.source.read(t_s)
        if rssi is not None:
            self._put(beacon, t_ns, rssi)

    def _put(self, beacon: HostedBeacon, stamp_ns: int, rssi: float) -> None:
        sample = RssiSample(beacon=beacon.ident, seq=beacon.seq, stamp_ns=stamp_ns, rssi_dbm=rssi)
        # The Zenoh timestamp says when the sample left (its stamp: what time it is for).
        beacon.rssi.put(encode(sample), timestamp=self.session.new_timestamp())
        beacon.seq += 1
