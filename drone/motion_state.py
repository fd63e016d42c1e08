"""Whether each target, and the group, stands still or walks: decided from the RSSI alone.

Every ``every_s`` the detector fits, per beacon and over each recent window of
``windows_s`` (the readings of the last w seconds, with the drone's position at each, and
none from before the last change of state), three models about the tracker's current
estimate (position p̂ now, velocity, p_t offset b̂):

    rssiᵢ = h(Pᵢ, zᵢ; p + v·τᵢ) + b + νᵢ,   τᵢ = tᵢ − now,   νᵢ ~ N(0, s²)

by a few Gauss–Newton steps on θ = (p, v, b) with weak priors on p (about p̂), v and b:
a walk (v free), rest (v = 0) and the walk held (v = the tracker's velocity while the
group walks; once it stands, the velocity each target had when it stopped). ``s²`` is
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
- *rest*: the log likelihood ratio of rest over the held walk, summed over the beacons:
  the group stands once, in ``confirm`` consecutive tests, it exceeds ``stop_nats`` in
  some window that tests every beacon heard while no beacon's Λ exceeds ``start_chi2``
  there. A direction the
  geometry does not observe (the tangent, seen from a hovering drone) weighs nothing
  either way.

The scenario's declaration is the initial state (a prior); only beacons whose estimate
the tracker trusted lately are tested, so a group keeps its state until its fixes are
known. A group never seen walking has no held walk, so only the Λ test can call it
moving. Pure: arrays in, states out; no clock, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.radio import RadioModel

_LN10 = math.log(10.0)
_PIN = 1e12
"""Prior information that holds a velocity where it is put (a model with v fixed)."""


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


@dataclass(frozen=True)
class WindowTest:
    """One window's test of the tested beacons (arrays in their order)."""

    velocity: np.ndarray
    """(k, 2) fitted velocity."""
    info: np.ndarray
    """(k, 2, 2) its information (inverse covariance)."""
    wald: np.ndarray
    """(k,) Λ: the likelihood ratio statistic of the walk over rest."""
    rest_nats: np.ndarray
    """(k,) log likelihood ratio of v = 0 over the held velocity (positive: rest)."""
    window_s: float
    valid: np.ndarray
    """(k,) the beacon had enough readings in the window and its fits are finite."""


@dataclass
class _Round:
    """One round of window tests in progress."""

    tested: np.ndarray
    start: np.ndarray
    held: np.ndarray
    windows: list[float]
    noise_db2: float
    made: list[WindowTest | None]


class MotionDetector:
    """Recent readings per slot and the motion state of each slot and of the group."""

    def __init__(
        self, model: RadioModel, config: MotionStateConfig, capacity: int, moving: bool
    ) -> None:
        self.model = model
        self.config = config
        self._gain = 10.0 * model.path_loss_exponent / _LN10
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

    def ensure(self, capacity: int) -> None:
        if capacity <= self._cap:
            return
        data, head, beacon, votes = self._data, self._head, self._beacon, self._beacon_votes
        trusted, walked, n = self._trusted_t, self._walked, self._cap
        self._alloc(max(capacity, 2 * n))
        self._data[:, :n] = data
        self._head[:n], self._beacon[:n], self._beacon_votes[:n] = head, beacon, votes
        self._trusted_t[:n], self._walked[:n] = trusted, walked

    def clear(self, slot: int) -> None:
        self._data[:, slot] = np.nan
        self._head[slot] = 0
        self._beacon[slot] = self.moving
        self._beacon_votes[slot] = 0
        self._trusted_t[slot] = -np.inf
        self._walked[slot] = 0.0

    def append(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Readings of distinct ``slots``: ``values`` is (k, 5) of t, x, y, z, rssi."""
        at = self._head[slots] % self._k
        self._data[:, slots, at] = values.T
        self._head[slots] += 1

    def beacon_moving(self, slots: np.ndarray) -> np.ndarray:
        """(k,) each slot's state: its target walks."""
        return self._beacon[slots].copy()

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
    ) -> bool:
        """Test the slots (every ``every_s``) against the tracker's estimates of them
        (rows in the order of ``slots``; ``offsets`` NaN where not estimated; those
        trusted within ``trust_hold_s``) with the ranging noise ``noise_db2`` (dB²); True
        when the group's state changed."""
        cfg = self.config
        self._trusted_t[slots[trusted]] = t_s
        if self._round is None:
            if t_s - self._test_t < cfg.every_s - 1e-9:
                return False
            self._test_t = t_s
            self._round = self._new_round(t_s, slots, positions, velocities, offsets, noise_db2)
            if self._round is None:
                return False
        # One window per control step: a round of tests spreads over as many steps.
        r = self._round
        with np.errstate(all="ignore"):
            r.made.append(
                self._test(t_s, r.windows[len(r.made)], r.tested, r.start, r.held, r.noise_db2)
            )
        if len(r.made) < len(r.windows):
            return False
        self._round = None
        tested, held, made = r.tested, r.held, r.made
        tests = [x for x in made if x is not None]
        if not tests:
            return False
        self.tests += 1
        walks = self._walks(tests)
        self._vote_beacons(tested, walks, tests)
        seen = self._rests(tests) if self.moving else self._walk_window(tests, walks)
        if seen is None and not self.moving:
            seen = self._walks_on(tests)
        self._votes = self._votes + 1 if seen is not None else 0
        if seen is None or self._votes < cfg.confirm:
            return False
        self._votes = 0
        self.since_s, self.onset_s = t_s, t_s - seen
        if self.moving:
            self._walked[tested] = held
        self.moving = not self.moving
        self.changes += 1
        if not self.moving:
            self._beacon[:] = False
        self._beacon_votes[:] = 0
        if self.moving and not self._beacon[tested].any():
            self._beacon[tested[walks | self._weak_walks(tests)]] = True
        return True

    def _new_round(
        self,
        t_s: float,
        slots: np.ndarray,
        positions: np.ndarray,
        velocities: np.ndarray,
        offsets: np.ndarray,
        noise_db2: float,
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
        # The walk the rest is weighed against: the tracker's velocity while the group
        # walks, and once it stands the velocity each target had (people walk on as
        # they walked; zero for a target never seen walking, which weighs nothing).
        held = fitted if self.moving else self._walked[tested]
        first = fitted if self.moving else np.zeros_like(fitted)
        start = np.concatenate([positions[use], first, np.nan_to_num(offsets[use, None])], 1)
        # No window reaches back past the last change: the readings before it belong
        # to the other state.
        span = t_s - self.since_s
        windows = sorted({min(w, span) for w in cfg.windows_s})
        return _Round(tested, start, held, windows, noise_db2, [])

    def _speeds_ok(self, x: WindowTest) -> np.ndarray:
        return np.hypot(x.velocity[:, 0], x.velocity[:, 1]) > self.config.min_speed_mps

    def _walks(self, tests: list[WindowTest]) -> np.ndarray:
        """(k,) the beacon's velocity is significant in some window."""
        cfg = self.config
        return np.any([(x.wald > cfg.start_chi2) & self._speeds_ok(x) for x in tests], axis=0)

    def _weak_walks(self, tests: list[WindowTest]) -> np.ndarray:
        """(k,) the beacon's velocity is at two standard deviations in some window."""
        return np.any([(x.wald > 4.0) & self._speeds_ok(x) for x in tests], axis=0)

    def _walk_window(self, tests: list[WindowTest], walks: np.ndarray) -> float | None:
        """The shortest window in which a beacon's velocity or the group's common one
        is significant (None: none)."""
        cfg = self.config
        least = max(cfg.group_min, cfg.group_share * self._heard)
        for x in tests:
            one = ((x.wald > cfg.start_chi2) & self._speeds_ok(x)).any()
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

    def _rests(self, tests: list[WindowTest]) -> float | None:
        """The shortest window in which every beacon heard is tested, the group's rest
        beats its held velocity by ``stop_nats`` and no beacon walks significantly
        (None: none)."""
        cfg = self.config
        for x in tests:
            # every target must stand: each one heard has a test in this window
            if np.count_nonzero(x.valid) < self._heard:
                continue
            if (
                float(x.rest_nats.sum()) > cfg.stop_nats
                and not ((x.wald > cfg.start_chi2) & self._speeds_ok(x)).any()
            ):
                return x.window_s
        return None

    def _vote_beacons(self, tested: np.ndarray, walks: np.ndarray, tests: list[WindowTest]) -> None:
        """Each beacon's own state, with the same hysteresis (reported; the group's
        state decides the fit)."""
        cfg = self.config
        rests = np.any(
            [(x.rest_nats > cfg.stop_nats) & ~((x.wald > cfg.start_chi2) & self._speeds_ok(x))
             for x in tests], axis=0)  # fmt: skip
        state = self._beacon[tested]
        other = np.where(state, rests, walks)
        votes = np.where(other, self._beacon_votes[tested] + 1, 0)
        flip = votes >= cfg.confirm
        self._beacon[tested] = np.where(flip, ~state, state)
        self._beacon_votes[tested] = np.where(flip, 0, votes)

    def _inflation(self, t: np.ndarray, w: np.ndarray, e: np.ndarray) -> np.ndarray:
        """(k,) how many readings count as one: the residuals' variance of their means
        over blocks of ``block_s`` against their own (≈ 1 for independent noise, the
        readings per block for noise that holds over a block — a shadowing field the
        drone flies through reads as a slow drift), at least 1, at most
        ``inflation_max``."""
        cfg = self.config
        k = len(e)
        start = np.min(np.where(w > 0, t, np.inf), axis=1, keepdims=True)
        block = np.where(w > 0, np.floor((t - start) / cfg.block_s), 0.0).astype(np.int64)
        nb = int(block.max()) + 1 if block.size else 1
        flat = (np.arange(k)[:, None] * nb + block).ravel()
        sums = np.bincount(flat, (e * w).ravel(), k * nb).reshape(k, nb)
        counts = np.bincount(flat, w.ravel(), k * nb).reshape(k, nb)
        used = counts > 0
        between = np.where(used, sums * sums / np.maximum(counts, 1.0), 0.0).sum(axis=1)
        n = w.sum(axis=1)
        within = np.einsum("ij,ij->i", w, e * e)
        ratio = (between / np.maximum(used.sum(axis=1), 1)) / np.maximum(within / n, 1e-300)
        return np.clip(np.nan_to_num(ratio, nan=1.0), 1.0, cfg.inflation_max)

    def _test(
        self,
        t_s: float,
        window_s: float,
        slots: np.ndarray,
        start: np.ndarray,
        held: np.ndarray,
        noise_db2: float,
    ) -> WindowTest | None:
        cfg = self.config
        inside = self._data[0, slots] >= t_s - window_s - 1e-9
        n = inside.sum(axis=1)
        if not (n >= cfg.min_readings).any():
            return None
        # The newest columns of each ring, as many as the fullest window holds.
        last = int(n.max())
        cols = (self._head[slots, None] - 1 - np.arange(last)[None, :]) % self._k
        t, x, y, z, p = (self._data[i, slots[:, None], cols] for i in range(5))
        w = (np.isfinite(t) & (t >= t_s - window_s - 1e-9)).astype(np.float64)
        n = w.sum(axis=1)
        t, x, y, z, p = (np.nan_to_num(a) for a in (t, x, y, z, p))
        data = (np.where(w > 0, t - t_s, 0.0), x, y, z, p, w)
        ip, iv = 1.0 / cfg.position_prior_m**2, 1.0 / cfg.speed_prior_mps**2
        prior = np.diag([ip, ip, iv, iv, 1.0 / cfg.offset_prior_db**2])
        centre = start.copy()
        centre[:, 2:5] = 0.0
        floor = max(noise_db2, cfg.noise_floor_db**2)
        # The walk: v free, and the noise level s² it leaves.
        theta, cost, a, s2, e = self._fit(data, start, prior, centre, floor, None)
        inflation = self._inflation(t, w, e)
        # Rest (v = 0) and the held walk (v = the tracker's), at the same s².
        pin = prior.copy()
        pin[2, 2] = pin[3, 3] = _PIN
        # (from the walk's fit: the same place, the velocity pinned)
        still = theta.copy()
        still[:, 2:4] = 0.0
        at_rest = centre.copy()
        _, cost_rest, _, _, _ = self._fit(data, still, pin, at_rest, floor, s2)
        # …and from the tracker's place: rest is as good as its best basin.
        still = start.copy()
        still[:, 2:4] = 0.0
        _, other, _, _, _ = self._fit(data, still, pin, at_rest, floor, s2)
        cost_rest = np.fmin(cost_rest, other)
        walk = theta.copy()
        walk[:, 2:4] = held
        at_held = centre.copy()
        at_held[:, 2:4] = held
        _, cost_held, _, _, _ = self._fit(data, walk, pin, at_held, floor, s2)
        cov = np.linalg.inv(a + 1e-9 * np.eye(5))[:, 2:4, 2:4] * inflation[:, None, None]
        info = np.linalg.inv(cov + 1e-12 * np.eye(2))
        v = theta[:, 2:4]
        # The likelihood ratios, less the priors' share of the costs, per effective
        # reading (the inflation).
        lr_walk = np.maximum(cost_rest - cost, 0.0) / inflation
        lr_rest = 0.5 * (cost_held - cost_rest) / inflation
        finite = np.isfinite(info).all(axis=(1, 2)) & np.isfinite(v).all(axis=1)
        valid = (n >= cfg.min_readings) & finite & np.isfinite(lr_walk) & np.isfinite(lr_rest)
        v = np.where(valid[:, None], v, 0.0)
        # The information scaled so that its quadratic form at v̂ is the likelihood
        # ratio (the curvature the data show along the fitted velocity, not the
        # linearisation's): the group's common velocity is then weighed as the
        # beacons' own tests are.
        wald = np.einsum("ki,kij,kj->k", v, info, v)
        calibre = np.where(wald > 0.0, lr_walk / np.maximum(wald, 1e-300), 0.0)
        info = np.where(valid[:, None, None], info * np.minimum(calibre, 1.0)[:, None, None], 0.0)
        return WindowTest(
            v,
            info,
            np.where(valid, lr_walk, 0.0),
            np.where(valid, lr_rest, 0.0),
            window_s,
            valid,
        )

    def _fit(
        self,
        data: tuple[np.ndarray, ...],
        start: np.ndarray,
        prior: np.ndarray,
        centre: np.ndarray,
        floor: float,
        s2_fixed: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Gauss–Newton steps from ``start``: (θ, cost, normal matrix, s², residuals).
        The cost is the χ² of the data at s² plus the prior's quadratic term; s² is the
        residual mean square (at least ``floor``) unless ``s2_fixed``."""
        cfg = self.config
        tau, x, y, z, p, w = data
        n = w.sum(axis=1)
        theta = start.copy()
        s2 = np.full(len(theta), floor) if s2_fixed is None else s2_fixed
        a = np.zeros((len(theta), 5, 5))
        best = np.full(len(theta), np.inf)
        for step_no in range(cfg.steps + 1):
            dx = x - (theta[:, 0:1] + theta[:, 2:3] * tau)
            dy = y - (theta[:, 1:2] + theta[:, 3:4] * tau)
            rho = np.maximum(dx * dx + dy * dy + z * z, 1e-6)
            e = p - self.model.mean_rssi(rho) - theta[:, 4:5]
            rss = np.einsum("ij,ij->i", w, e * e)
            if s2_fixed is None:
                s2 = np.maximum(floor, rss / np.maximum(n - 5.0, 1.0))
            off = theta - centre
            cost = rss / s2 + np.einsum("ki,ij,kj->k", off, prior, off)
            best = np.where(np.isfinite(cost), np.minimum(best, cost), best)
            g = self._gain / rho
            jac = np.stack([g * dx, g * dy, g * dx * tau, g * dy * tau, np.ones_like(g)], 2)
            jw = jac * (w / s2[:, None])[:, :, None]
            jwt = jw.transpose(0, 2, 1)
            a = jwt @ jac + prior
            if step_no == cfg.steps:
                break
            b = (jwt @ e[:, :, None])[:, :, 0] - off @ prior
            step = np.linalg.solve(a + 1e-9 * np.eye(5), b[:, :, None])[:, :, 0]
            ok = np.asarray(np.isfinite(step).all(axis=1))
            theta = np.where(ok[:, None], theta + step, theta)
        # At a fixed s², the least cost any step reached (a Gauss–Newton step may
        # overshoot); with s² re-estimated, the last.
        return theta, cost if s2_fixed is None else best, a, s2, e
