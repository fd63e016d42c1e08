"""The drone's RSSI intake: raw samples in, checked samples out; no Zenoh, no clock.

The node's intake thread only moves bytes: it :meth:`RssiIntake.push`\\ es each raw
sample (key, payload, receipt time, publish delay, the publishing session's id); each
control tick :meth:`RssiIntake.take` decodes and checks what is queued and returns the
samples due at that tick. Liveliness changes come in through :meth:`admit` and
:meth:`leave`.

Membership: a beacon belongs to the group exactly while its liveliness token
``alive/beacon/<id>`` is alive. At most ``max_beacons`` tokens are admitted (the rest are
refused and counted, ``beacon/refused``, before anything is allocated for them), and RSSI
of any other id is dropped before it is decoded further than its key
(``rssi/not_member``): a stranger that holds no token never joins, and no table grows
with the ids it makes up.

Sequence numbers are tracked per *session* of a beacon: per publishing Zenoh session
(the id of the sample's Zenoh timestamp, which every beacon sets) within the lifetime of
its token; a new token starts afresh. So a restarted beacon (a new session, a new token)
and a forged sample (another session) never make the genuine samples look repeated. At
most :data:`SESSIONS_PER_BEACON` sessions are tracked per beacon (the oldest is
forgotten, ``rssi/session_evicted``). Within one session a seq that does not grow is
``rssi/repeated``; one that jumps further ahead than the stamps explain is
``rssi/seq_jump`` (dropped without moving the seq on); a gap is counted as ``rssi/lost``.

Other drops: ``rssi/key`` (not a beacon RSSI key), ``rssi/decode``, ``rssi/mismatch``
(the beacon field disagrees with the key), ``rssi/future`` (stamped more than
:data:`FUTURE_LIMIT_NS` after the tick), ``rssi/oversize`` (a payload longer than
:data:`MAX_PAYLOAD_BYTES`, refused before it is copied out of Zenoh), ``rssi/overflow``
(the queue holds :data:`INTAKE_BUDGET_BYTES`), ``rssi/superseded`` (a late tick folds
only the newest sample of each beacon).

Memory: what waits between two ticks is bounded in bytes, whatever the ids and payloads
that arrive: at most :data:`INTAKE_BUDGET_BYTES` queued (each sample counted as its
payload, its key and :data:`RAW_OVERHEAD_BYTES`), every payload at most
:data:`MAX_PAYLOAD_BYTES`; the tables grow only with the members (at most ``max_beacons``,
:data:`SESSIONS_PER_BEACON` sessions each). Once the queue holds half its budget (a
flood, or ticks that fall behind) the pushing thread sheds the samples of non-members
and bad keys itself (counted as ``rssi/not_member``, ``rssi/key``), keeping the rest of
the room for the members.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from shared.clock import FUTURE_LIMIT_NS, NS_PER_S, append_bounded
from shared.drops import DropLog
from shared.errors import MessageError
from shared.messages import RssiSample, decode

INTAKE_BUDGET_BYTES = 16 << 20
"""What the samples queued between two ticks may hold before new ones are dropped
(``rssi/overflow``): ≈ 37 000 samples of ≈ 450 bytes each, 1.8 s of 200 beacons at
10 Hz and time scale 10."""
RAW_OVERHEAD_BYTES = 384
"""What a queued sample costs besides its payload and key: the tuple, the strings' and
ints' headers, the receipt time, the delay and the session id (≈ 330 bytes measured with
tracemalloc for an 80-byte payload)."""
MAX_PAYLOAD_BYTES = 8 << 10
"""The longest RSSI payload taken in: an :class:`~shared.messages.RssiSample` encodes to
≈ 80 bytes, its largest valid one to well under 1 KB; a bad one up to this long is decoded
and counted by what is wrong with it (``rssi/decode``)."""
DELAY_KEEP = 200_000
SEQ_RATE_MARGIN = 2.0
SEQ_JUMP_SLACK = 20
"""A seq may run ahead of the session's last one by at most ``SEQ_RATE_MARGIN`` × the
RSSI rate × the stamps' difference + ``SEQ_JUMP_SLACK``."""
SESSIONS_PER_BEACON = 4


class Raw(NamedTuple):
    """One sample as the intake thread took it."""

    key: str
    payload: bytes
    received_ns: int
    """Receipt on the mission clock."""
    delay_ns: int | None
    """Wall ns from publication (the sample's Zenoh timestamp) to receipt, if stamped."""
    source: str | None
    """The publishing session (its Zenoh timestamp's id), if stamped."""


@dataclass
class IntakeStats:
    """What the intake accepted, for the node's summary."""

    received: int = 0
    delays_ns: list[int] = field(default_factory=list)
    """Wall ns from a sample's publication to its receipt (bounded)."""
    age_ns: list[int] = field(default_factory=list)
    """Wall ns from a sample's stamp (the time its reading is for) to its receipt."""

    def add(self, delay_ns: int | None, age_ns: int) -> None:
        if delay_ns is not None:
            append_bounded(self.delays_ns, delay_ns, DELAY_KEEP)
        append_bounded(self.age_ns, age_ns, DELAY_KEEP)


class RssiIntake:
    """Checks raw RSSI samples against membership, keys, types and seq (module doc)."""

    def __init__(
        self,
        beacon_of_key: Callable[[str], str | None],
        drops: DropLog,
        *,
        max_beacons: int,
        rate_hz: float,
        time_scale: float,
    ) -> None:
        self._beacon_of_key = beacon_of_key
        self._drops = drops
        self.dropped: Counter[str] = drops.counts
        self.max_beacons = max_beacons
        self._time_scale = time_scale
        self._seq_rate_per_ns = SEQ_RATE_MARGIN * rate_hz / NS_PER_S
        self._queue: deque[Raw] = deque()
        self._pushed_bytes = 0
        """Bytes (:func:`_cost`) ever queued; written by the pushing thread only."""
        self._taken_bytes = 0
        """Bytes ever taken out of the queue; written by the tick only."""
        self.overflow = 0
        """Samples refused by a full queue; written by the pushing thread only."""
        self.oversize = 0
        """Payloads refused as longer than :data:`MAX_PAYLOAD_BYTES`; written by the
        pushing thread only."""
        self.shed: Counter[str] = Counter()
        """Samples the pushing thread dropped by reason (a queue half full: non-members,
        bad keys); written by the pushing thread only."""
        self.members: dict[str, dict[str | None, tuple[int, int]]] = {}
        """Per member beacon, per session: (seq, stamp_ns) of its newest sample."""
        self.refused = 0
        """Tokens refused because ``max_beacons`` were members."""
        self.admitted = 0
        """Tokens admitted (a beacon that leaves and comes back counts twice)."""
        self._held: list[tuple[str, RssiSample]] = []
        self.stats = IntakeStats()

    # -- the intake thread's side --------------------------------------------------------
    def fits(self, payload_bytes: int) -> bool:
        """Whether a payload of this length is taken in (the pusher asks before copying
        it); one that is not is counted (``rssi/oversize``)."""
        if payload_bytes <= MAX_PAYLOAD_BYTES:
            return True
        self.oversize += 1
        return False

    def push(self, raw: Raw) -> None:
        """Queue one raw sample (any thread; one pusher), unless the queue holds
        :data:`INTAKE_BUDGET_BYTES` or the payload is too long (both counted)."""
        if not self.fits(len(raw.payload)):
            return
        cost = _cost(raw)
        queued = self.queued_bytes
        if queued + cost > INTAKE_BUDGET_BYTES:
            self.overflow += 1
            return
        if 2 * queued > INTAKE_BUDGET_BYTES:
            beacon = self._beacon_of_key(raw.key)
            if beacon is None or beacon not in self.members:
                self.shed["rssi/key" if beacon is None else "rssi/not_member"] += 1
                return
        self._pushed_bytes += cost
        self._queue.append(raw)

    @property
    def queued_bytes(self) -> int:
        """What the queue holds now (:data:`RAW_OVERHEAD_BYTES` per sample included)."""
        return self._pushed_bytes - self._taken_bytes

    # -- membership ----------------------------------------------------------------------
    def admit(self, beacon: str) -> bool:
        """``beacon``'s token appeared: it is a member (seq tracking afresh) unless the
        group is full (False, counted)."""
        if beacon not in self.members and len(self.members) >= self.max_beacons:
            self.refused += 1
            self.dropped["beacon/refused"] += 1
            return False
        if beacon not in self.members:
            self.admitted += 1
        self.members[beacon] = {}
        return True

    def leave(self, beacon: str) -> bool:
        """``beacon``'s token went away; True if it was a member."""
        return self.members.pop(beacon, None) is not None

    # -- the control tick's side ---------------------------------------------------------
    def take(self, t_ns: int, coalesce: bool = False) -> list[tuple[str, RssiSample]]:
        """The members' samples of time <= ``t_ns`` queued so far (and held from before),
        checked; later ones are held for a later tick. ``coalesce`` (the loop is behind):
        only the newest of each beacon, the others counted as ``rssi/superseded``."""
        accepted, self._held = self._held, []
        queue = self._queue
        taken = 0
        for _ in range(len(queue)):
            raw = queue.popleft()
            taken += _cost(raw)
            sample = self._check(raw, t_ns)
            if sample is not None:
                accepted.append((sample.beacon, sample))
        self._taken_bytes += taken
        members = self.members
        due = [(b, s) for b, s in accepted if s.stamp_ns <= t_ns]
        self._held = [(b, s) for b, s in accepted if s.stamp_ns > t_ns]
        if any(b not in members for b, _ in due):  # held while its token went away
            left = [(b, s) for b, s in due if b not in members]
            self.dropped["rssi/not_member"] += len(left)
            due = [(b, s) for b, s in due if b in members]
        if coalesce:
            newest = dict(due)
            if len(due) > len(newest):
                self.dropped["rssi/superseded"] += len(due) - len(newest)
            due = list(newest.items())
        return due

    @property
    def held(self) -> list[tuple[str, RssiSample]]:
        """Samples of a time after the last tick (their beacon is ahead of us)."""
        return list(self._held)

    def _check(self, raw: Raw, t_ns: int) -> RssiSample | None:
        key = raw.key
        beacon = self._beacon_of_key(key)
        if beacon is None:
            self._drop("rssi/key", key)
            return None
        sessions = self.members.get(beacon)
        if sessions is None:
            self._drop("rssi/not_member", key)
            return None
        try:
            sample = decode(RssiSample, raw.payload)
        except MessageError as exc:
            self._drop("rssi/decode", key, str(exc))
            return None
        if sample.beacon != beacon:
            self._drop("rssi/mismatch", key, f"beacon field {sample.beacon!r}")
            return None
        if sample.stamp_ns > t_ns + FUTURE_LIMIT_NS:
            self._drop("rssi/future", key, f"stamp {sample.stamp_ns} at tick {t_ns}")
            return None
        previous = sessions.get(raw.source)
        if previous is not None:
            last, last_stamp_ns = previous
            if sample.seq <= last:
                self._drop("rssi/repeated", key, f"seq {sample.seq} after {last}")
                return None
            elapsed_ns = max(0, sample.stamp_ns - last_stamp_ns)
            if sample.seq - last > elapsed_ns * self._seq_rate_per_ns + SEQ_JUMP_SLACK:
                self._drop("rssi/seq_jump", key, f"seq {sample.seq} after {last}")
                return None
            if sample.seq > last + 1:
                self.dropped["rssi/lost"] += sample.seq - last - 1
            del sessions[raw.source]  # re-inserted below: the dict's order is recency
        elif len(sessions) >= SESSIONS_PER_BEACON:
            del sessions[next(iter(sessions))]
            self.dropped["rssi/session_evicted"] += 1
        sessions[raw.source] = (sample.seq, sample.stamp_ns)
        self.stats.received += 1
        self.stats.add(raw.delay_ns, round((raw.received_ns - sample.stamp_ns) / self._time_scale))
        return sample

    def _drop(self, reason: str, key: str, detail: str = "") -> None:
        self._drops.drop(reason, key, detail)

    def counts(self) -> Counter[str]:
        """Every drop so far by reason, the queue's overflow included."""
        dropped = Counter(dict(self.dropped))  # dict(): one C-level copy
        dropped.update(dict(self.shed))
        if self.overflow:
            dropped["rssi/overflow"] += self.overflow
        if self.oversize:
            dropped["rssi/oversize"] += self.oversize
        return dropped


def _cost(raw: Raw) -> int:
    """What ``raw`` counts against :data:`INTAKE_BUDGET_BYTES`."""
    return len(raw.payload) + len(raw.key) + RAW_OVERHEAD_BYTES
