"""Whether each target, and the group, stands still or walks: decided from the RSSI alone.

Every ``every_s`` the detector fits, per beacon and over each recent window of
``windows_s`` (the readings of the last w seconds, with the drone's position at each, and
none from before the last change of state), three models about the tracker's current
estimate (position p̂ now, velocity, p_t offset b̂):

    rssiᵢ = h(Pᵢ, zᵢ; p + v·τᵢ) + b + νᵢ,   τᵢ = tᵢ − now,   νᵢ ~ N(0, s²)

by a few Gauss–Newton steps on θ = (p, v, b) with weak priors on p (about p̂), v and b:
a walk (v free), rest (v = 0) and the walk held (while the group walks, the velocity
the tracker had at the window's start, weighed with the information it had on it —
a fit that has followed a target into a stop holds it slower and slower, and a velocity
known poorly is no walk that rest can beat; once it stands, the velocity each target
had when it stopped, held exactly). ``s²`` is
the ranging noise the tracker estimates, or the walk's residual mean square where that
is larger (an F-type test: a model error the noise model misses does not read as
motion), never below ``noise_floor_db``²; residuals correlated from one reading to the
next (a shadowing field the drone flies through) count for fewer readings. From the
fits' costs, the likelihood ratios:

- *a walk*: Λ = χ²(rest) − χ²(walk), χ²₂ under a static target, per beacon, and for the
  group's common velocity (the beacons' information, scaled to their Λ): the group walks
  once, in ``confirm`` consecutive tests, a beacon's or the common Λ exceeds
  ``start_chi2`` at a speed above ``min_speed_mps`` — or the walk it had beats rest by
  ``stop_nats`` (people walk on as they walked);
- *rest*: the log likelihood ratio of rest over the held walk (where the tracker holds
  every target slower than ``min_speed_mps``: over the slowest walk), summed over the
  beacons (a beacon whose own walk is at two standard deviations, Λ > 4, counts only
  against rest: rest beating a held walk that is wrong tells nothing of rest; and where
  two or more are held walking none counts for more than ``beacon_nats_max``, so no one
  wrong fix calls it): the group stands
  once, in ``confirm`` consecutive tests, it exceeds ``stop_nats`` in some window that
  tests every beacon heard while no beacon's Λ exceeds ``start_chi2`` there. A direction
  the geometry does not observe (the tangent, seen from a hovering drone) weighs nothing
  either way.

A group found standing is also called walking on (:meth:`MotionDetector.walk_on`) by the
tracker, when the static fit made at the stop finds its residuals drifting along the
path rather than by place (:mod:`drone.static_noise`): at 2 dB a slow walk's Λ grows too
slowly (16–24 within 10 s against ``start_chi2``) while the drift stands out sooner.

The scenario's declaration is the initial state (a prior); only beacons whose estimate
the tracker trusted lately are tested, so a group keeps its state until its fixes are
known. A group never seen walking has no held walk, so only the Λ test can call it
moving. Pure: arrays in, states out; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drone.motion_windows import Rings, WindowTest, WindowTester
from drone.past_walks import PastWalks
from shared.radio import RadioModel

WEAK_CHI2 = 4.0
"""Λ of a velocity at two standard deviations: too weak a walk to start on, enough to name
the beacons that walk once the group does, and to make a beacon's rest evidence count
only against rest (:meth:`MotionDetector._rests`)."""


@dataclass(frozen=True)
class MotionStateConfig:
    windows_s: tuple[float, ...] = (4.0, 8.0, 16.0, 24.0)
    """The recent windows tested (s): a short one sees a change soon, a long one sees a
    slow walk through noise."""
    every_s: float = 1.0
    """A round of tests this often (s): one window per control step."""
    capacity: int = 256
    """Readings kept per beacon (at least the longest window at the reading rate)."""
    min_readings: int = 20
    """A window with fewer readings of a beacon is not tested for it."""
    start_chi2: float = 36.0
    """Λ above which a velocity counts as significant (χ²₂ tail e⁻¹⁸ ≈ 1.5·10⁻⁸)."""
    stop_nats: float = 8.0
    """Log likelihood ratio by which rest must beat the held velocity."""
    beacon_nats_max: float = 4.0
    """The most one beacon's rest counts for toward ``stop_nats`` where two or more are
    held walking: such a group is called standing on the evidence of two targets at least
    (Fig. 7 at 2 dB, noise seed 6: one target held at 0.34 m/s 24 s before, standing in
    truth, gave 23 nats alone). A lone walker (a straggler) is its own evidence."""
    min_speed_mps: float = 0.03
    """A significant velocity slower than this is not a walk (a model error of the
    drone's own path, not a person)."""
    confirm: int = 2
    """Consecutive tests that must agree before the state changes (hysteresis)."""
    noise_floor_db: float = 1e-3
    position_prior_m: float = 2.0
    """The tracker's position is the fit's prior, this wide (m): a hovering drone
    reads a range, not a bearing, and the test must not wander along the circle."""
    offset_prior_db: float = 3.0
    speed_prior_mps: float = 1.0
    steps: int = 3
    """Gauss–Newton steps per test, from the tracker's estimate."""
    block_s: float = 1.0
    inflation_max: float = 100.0
    """Residuals that hold over blocks of ``block_s`` count for fewer readings, down to
    one in this many (see ``_inflation``)."""
    group_min: int = 3
    """The group's common velocity is tested over at least this many beacons…"""
    group_share: float = 0.5
    """…and this share of the beacons heard."""
    trust_hold_s: float = 15.0
    """A beacon is tested while its estimate was trusted this recently (s): a moving
    fit loses its trust when its target stops, which is what the test must see."""


@dataclass
class _Round:
    """One round of window tests in progress."""

    tested: np.ndarray
    start: np.ndarray
    held: list[np.ndarray]
    """Per window, (k, 2) the held velocities."""
    held_info: list[np.ndarray] | None
    """Per window, (k, 2, 2) the information on them (None: held exactly)."""
    windows: list[float]
    fitted: np.ndarray
    """(k, 2) the tracker's velocities now."""
    noise_db2: float
    pose_var_m2: float
    made: list[WindowTest | None]
    no_walk_held: bool = False
    """The group is held walking but no target is held as fast as ``min_speed_mps``."""


class MotionDetector:
    """Recent readings per slot and the motion state of each slot and of the group."""

    def __init__(
        self, model: RadioModel, config: MotionStateConfig, capacity: int, moving: bool
    ) -> None:
        self.model = model
        self.config = config
        self._tester = WindowTester(model, config)
        self._k = config.capacity
        self.moving = moving
        """The group's state: some target walks."""
        self._alloc(capacity)
        self._votes = 0
        """Consecutive tests that called for the other group state."""
        self._test_t = -math.inf
        self._round: _Round | None = None
        self._heard = 0
        self.since_s = -math.inf
        """Readings from this time on are tested: the last change was found then (a
        window reaching further back would mix the two states)."""
        self.onset_s = -math.inf
        """The earliest the last change can have begun: the start of the shortest
        window that showed it (the readings a fit for the new state starts from)."""
        self.tests = 0
        """Tests made (a test needs trusted fixes)."""
        self.changes = 0
        """Times the group's state changed."""

    def _alloc(self, capacity: int) -> None:
        self._cap = capacity
        self._data = np.full((5, capacity, self._k), np.nan)
        """Rows t, x, y, z, rssi; a ring of columns per slot."""
        self._head = np.zeros(capacity, dtype=np.int64)
        self._beacon = np.full(capacity, self.moving)
        self._beacon_votes = np.zeros(capacity, dtype=np.int64)
        self._trusted_t = np.full(capacity, -np.inf)
        self._walked = np.zeros((capacity, 2))
        """Each slot's velocity when the group last stopped (zero: never seen walking)."""
        rounds = math.ceil(max(self.config.windows_s) / self.config.every_s) + 2
        self._past = PastWalks(capacity, rounds)
        """The tracker's velocities at the rounds of the walk since it was found."""

    def ensure(self, capacity: int) -> None:
        if capacity <= self._cap:
            return
        data, head, beacon, votes = self._data, self._head, self._beacon, self._beacon_votes
        trusted, walked, n = self._trusted_t, self._walked, self._cap
        past = self._past
        self._alloc(max(capacity, 2 * n))
        self._data[:, :n] = data
        self._head[:n], self._beacon[:n], self._beacon_votes[:n] = head, beacon, votes
        self._trusted_t[:n], self._walked[:n] = trusted, walked
        self._past = past.grown(self._cap)

    def clear(self, slot: int) -> None:
        self._data[:, slot] = np.nan
        self._head[slot] = 0
        self._beacon[slot] = self.moving
        self._beacon_votes[slot] = 0
        self._trusted_t[slot] = -np.inf
        self._walked[slot] = 0.0
        self._past.clear(slot)

    def append(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Readings of distinct ``slots``: ``values`` is (k, 5) of t, x, y, z, rssi."""
        at = self._head[slots] % self._k
        self._data[:, slots, at] = values.T
        self._head[slots] += 1

    def beacon_moving(self, slots: np.ndarray) -> np.ndarray:
        """(k,) each slot's state: its target walks."""
        return self._beacon[slots].copy()

    def _ring(self, slots: np.ndarray) -> Rings:
        """The rings of ``slots``: every ring's readings, the slots, their heads and the
        rings' length."""
        return self._data, slots, self._head[slots], self._k

    def recent(self, slots: np.ndarray, since_s: float) -> list[np.ndarray]:
        """Per slot, its kept readings from ``since_s`` on, (n, 5) in time order."""
        out = []
        for s in slots:
            rows = self._data[:, s].T
            rows = rows[np.isfinite(rows[:, 0]) & (rows[:, 0] >= since_s)]
            out.append(rows[np.argsort(rows[:, 0], kind="stable")])
        return out

    # -- the test ------------------------------------------------------------------

    def update(
        self,
        t_s: float,
        slots: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
        offsets: np.ndarray,
        trusted: np.ndarray,
        noise_db2: float,
        pose_var_m2: float = 0.0,
        velocity_cov: np.ndarray | None = None,
    ) -> bool:
        """Test the slots (every ``every_s``) against the tracker's estimates of them
        (rows in the order of ``slots``; ``offsets`` NaN where not estimated; those
        trusted within ``trust_hold_s``) with the ranging noise ``noise_db2`` (dB²) and
        the variance ``pose_var_m2`` (m²) of the drone positions the readings are tagged
        with; ``velocity_cov`` (k, 2, 2) the velocities' covariances (None: exact).
        True when the group's state changed."""
        cfg = self.config
        self._trusted_t[slots[trusted]] = t_s
        if self._round is None:
            if t_s - self._test_t < cfg.every_s - 1e-9:
                return False
            self._test_t = t_s
            self._round = self._new_round(
                t_s, slots, positions, velocities, offsets, noise_db2, pose_var_m2, velocity_cov
            )
            if self._round is None:
                return False
        # One window per control step: a round of tests spreads over as many steps.
        r = self._round
        i = len(r.made)
        with np.errstate(all="ignore"):
            r.made.append(
                self._tester.test(
                    t_s,
                    r.windows[i],
                    self._ring(r.tested),
                    r.tested,
                    r.start,
                    r.held[i],
                    r.noise_db2,
                    r.pose_var_m2,
                    r.no_walk_held,
                    None if r.held_info is None else r.held_info[i],
                )
            )
        if len(r.made) < len(r.windows):
            return False
        self._round = None
        return self._decide(t_s, r.tested, r.fitted, [x for x in r.made if x is not None])

    def _decide(
        self, t_s: float, tested: np.ndarray, fitted: np.ndarray, tests: list[WindowTest]
    ) -> bool:
        """The round's verdict from its window tests: the beacons' votes, then the group's
        state (changed only after ``confirm`` rounds that agree); True when it changed."""
        cfg = self.config
        if not tests:
            return False
        self.tests += 1
        walks = self._walks(tests)
        self._vote_beacons(tested, walks, tests)
        seen = self._rests(tests, fitted) if self.moving else self._walk_window(tests, walks)
        if seen is None and not self.moving:
            seen = self._walks_on(tests)
        self._votes = self._votes + 1 if seen is not None else 0
        if seen is None or self._votes < cfg.confirm:
            return False
        if self.moving:
            # The tracker's walk now, not the older one the windows weighed: it finds the
            # walk resumed sooner (stop_and_go at 2 dB, noise seeds 1-50, the 33 stops
            # found: followed again after a median 14.2 s, 9 after more than 20 s,
            # against 17.2 s and 12).
            self._walked[tested] = fitted
        self._change(t_s, t_s - seen)
        if not self.moving:
            self._beacon[:] = False
        if self.moving and not self._beacon[tested].any():
            self._beacon[tested[walks | self._weak_walks(tests)]] = True
        return True

    def walk_on(self, t_s: float, onset_s: float) -> None:
        """The group walks on, found otherwise than by a test (the static fit's residuals
        drift along the path); the beacons keep their own states."""
        if not self.moving:
            self._round = None
            self._change(t_s, onset_s)

    def _change(self, t_s: float, onset_s: float) -> None:
        """The group's state flips at ``t_s``, the change begun by ``onset_s``: the
        votes for it start again."""
        self.since_s, self.onset_s = t_s, onset_s
        self.moving = not self.moving
        self.changes += 1
        self._votes = 0
        self._beacon_votes[:] = 0
        self._past.forget()

    def _new_round(
        self,
        t_s: float,
        slots: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
        offsets: np.ndarray,
        noise_db2: float,
        pose_var_m2: float,
        velocity_cov: np.ndarray | None,
    ) -> _Round | None:
        """The beacons to test and what to test them against (None: none to test)."""
        cfg = self.config
        self._heard = len(slots)
        recent = t_s - self._trusted_t[slots] <= cfg.trust_hold_s
        use = recent & np.isfinite(positions).all(axis=1)
        if not use.any():
            return None
        tested = slots[use]
        fitted = np.where(np.isfinite(velocities[use]), velocities[use], 0.0)
        first = fitted if self.moving else np.zeros_like(fitted)
        start = np.concatenate([positions[use], first, np.nan_to_num(offsets[use, None])], 1)
        # No window reaches back past the last change: the readings before it belong
        # to the other state.
        span = t_s - self.since_s
        windows = sorted({min(w, span) for w in cfg.windows_s})
        # The walk the rest is weighed against: while the group walks, the tracker's
        # velocity at each window's start (with its information), and once it stands the
        # velocity each target had (people walk on as they walked; zero for a target
        # never seen walking, which weighs nothing).
        held: list[np.ndarray] = [self._walked[tested]] * len(windows)
        held_info: list[np.ndarray] | None = None
        if self.moving:
            cov = None if velocity_cov is None else velocity_cov[use]
            self._past.keep(t_s, tested, fitted, cov)
            past = [self._past.at(t_s - w, tested) for w in windows]
            held = [v for v, _ in past]
            held_info = None if cov is None else [info for _, info in past]
        # A group held walking whose every target the tracker holds slower than a walk
        # (declared walking, standing from the start: held at 0.1-1 cm/s) has no walk
        # that rest could beat: rest is weighed against the slowest walk instead. Where
        # some target is held walking the others stay held as they are: raised too, their
        # rest outvoted a straggler that still walks (straggler preset at 2 dB, noise
        # seeds 23, 44, 19: in view 75 / 45 / 31 % of the time fell to 32 / 24 / 20 %).
        slow = bool((np.hypot(fitted[:, 0], fitted[:, 1]) < cfg.min_speed_mps).all())
        return _Round(tested, start, held, held_info, windows, fitted, noise_db2, pose_var_m2, [],
                      self.moving and slow)  # fmt: skip

    def _walking(self, x: WindowTest, chi2: float) -> np.ndarray:
        """(k,) in window ``x`` the beacon's Λ exceeds ``chi2`` at a speed above
        ``min_speed_mps``."""
        speed = np.hypot(x.velocity[:, 0], x.velocity[:, 1])
        return (x.wald > chi2) & (speed > self.config.min_speed_mps)

    def _walks(self, tests: list[WindowTest]) -> np.ndarray:
        """(k,) the beacon's velocity is significant in some window."""
        return np.any([self._walking(x, self.config.start_chi2) for x in tests], axis=0)

    def _weak_walks(self, tests: list[WindowTest]) -> np.ndarray:
        """(k,) the beacon's velocity is at two standard deviations in some window."""
        return np.any([self._walking(x, WEAK_CHI2) for x in tests], axis=0)

    def _walk_window(self, tests: list[WindowTest], walks: np.ndarray) -> float | None:
        """The shortest window in which a beacon's velocity or the group's common one
        is significant (None: none)."""
        cfg = self.config
        least = max(cfg.group_min, cfg.group_share * self._heard)
        for x in tests:
            one = self._walking(x, cfg.start_chi2).any()
            if one:
                return x.window_s
            if np.count_nonzero(x.valid) < least:
                continue
            info = x.info.sum(axis=0)
            pull = np.einsum("kij,kj->i", x.info, x.velocity)
            v = np.linalg.solve(info + 1e-12 * np.eye(2), pull)
            wald = float(v @ info @ v)
            if wald > cfg.start_chi2 and math.hypot(*v) > cfg.min_speed_mps:
                return x.window_s
        return None

    def _walks_on(self, tests: list[WindowTest]) -> float | None:
        """The shortest window in which the walk the group had beats rest by
        ``stop_nats`` (None: none, or it never walked)."""
        for x in tests:
            if -float(x.rest_nats.sum()) > self.config.stop_nats:
                return x.window_s
        return None

    def _rests(self, tests: list[WindowTest], fitted: np.ndarray) -> float | None:
        """The shortest window in which every beacon heard is tested, the group's rest
        beats its held velocity by ``stop_nats`` and no beacon walks significantly
        (None: none); ``fitted`` (k, 2) the tracker's velocities now."""
        cfg = self.config
        walkers = np.count_nonzero(np.hypot(fitted[:, 0], fitted[:, 1]) >= cfg.min_speed_mps)
        for x in tests:
            # every target must stand: each one heard has a test in this window
            if np.count_nonzero(x.valid) < self._heard:
                continue
            # A beacon whose own velocity is at two standard deviations tells, where rest
            # beats its held walk, of a walk other than the held one, not of rest (Fig. 7
            # at 2 dB, noise seed 27: one target walking at 0.19 m/s, held at 0.10, Λ
            # 8.6–10.2, gave 8.9–9.5 of the 8.1–9.0 nats that called the group standing
            # at 39 s); where the held walk beats rest, it still counts against rest.
            weak = self._walking(x, WEAK_CHI2)
            own = np.minimum(x.rest_nats, cfg.beacon_nats_max) if walkers > 1 else x.rest_nats
            evidence = np.where(weak, np.minimum(x.rest_nats, 0.0), own)
            if float(evidence.sum()) > cfg.stop_nats and not self._walking(x, cfg.start_chi2).any():
                return x.window_s
        return None

    def _vote_beacons(self, tested: np.ndarray, walks: np.ndarray, tests: list[WindowTest]) -> None:
        """Each beacon's own state, with the same hysteresis (reported; the group's
        state decides the fit)."""
        cfg = self.config
        rests = np.any(
            [(x.rest_nats > cfg.stop_nats) & ~self._walking(x, cfg.start_chi2) for x in tests],
            axis=0,
        )
        state = self._beacon[tested]
        other = np.where(state, rests, walks)
        votes = np.where(other, self._beacon_votes[tested] + 1, 0)
        flip = votes >= cfg.confirm
        self._beacon[tested] = np.where(flip, ~state, state)
        self._beacon_votes[tested] = np.where(flip, 0, votes)
