"""Publishers that keep what a cut-off subscriber missed, bounded in bytes (zenoh-ext).

A :class:`CachedPublisher` is a zenoh-ext advanced publisher with a sample cache and a
heartbeat: a subscriber cut off for a while (a backhaul outage) sees the gap in the
sequence numbers once the heartbeat reaches it again and fetches what it missed from the
cache (the recorder, an advanced subscriber, does). Zenoh bounds such a cache only by
its number of samples; its bytes are that number times the payload size, and a payload
can grow (the drone's estimate holds one entry per member beacon: 386 KB with 2 000 of
them, measured with ``shared.messages.encode``). So the depth is chosen per payload size
(:func:`cache_depth`): the full depth (a span of wall time) while that fits
``budget_bytes``, fewer samples once the payloads are large. Zenoh fixes a cache's depth
when the publisher is declared, so a payload too large for the current depth makes the
publisher be declared anew with a smaller cache (the old cache goes, and with it what a
subscriber cut off at that moment had not fetched yet: counted in ``resized``); the depth
grows back once the payloads allow :data:`GROW_FACTOR` times more.
"""

from __future__ import annotations

import math

import zenoh
import zenoh.ext

SAMPLE_OVERHEAD_BYTES = 256
"""What a cached sample costs besides its payload (key, timestamp, Zenoh's bookkeeping),
counted against the budget."""
GROW_FACTOR = 4
"""The cache is declared anew with more samples only once this many times more fit: a
payload that wavers around a size never makes it be declared again and again."""
HEARTBEAT_S = 0.5
"""How often a cached publisher announces its newest sequence number, so that a
reconnected subscriber learns of a gap even while nothing new is published."""


def cache_depth(full_depth: int, payload_bytes: int, budget_bytes: int) -> int:
    """How many samples of ``payload_bytes`` to keep: ``full_depth``, or fewer so that as
    many samples of the payload size rounded up to a power of two (so a payload that grows
    a little does not change the depth) fit ``budget_bytes``; at least 1."""
    bucket = 1 << max(0, payload_bytes - 1).bit_length()
    return max(1, min(full_depth, budget_bytes // (bucket + SAMPLE_OVERHEAD_BYTES)))


def full_depth(wall_s: float, per_wall_s: float) -> int:
    """Samples published in ``wall_s`` at ``per_wall_s`` a second (at least 1)."""
    return max(1, math.ceil(wall_s * per_wall_s))


class CachedPublisher:
    """A ``BLOCK`` advanced publisher on ``key`` whose cache keeps at most ``depth``
    samples and about ``budget_bytes`` (module doc). ``put`` as a Zenoh publisher's."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        *,
        depth: int,
        budget_bytes: int,
        express: bool,
    ) -> None:
        self._session = session
        self.key = key
        self.full_depth = max(1, depth)
        self.budget_bytes = budget_bytes
        self._express = express
        self.depth = self.full_depth
        self.resized = 0
        """Times the publisher was declared anew with another cache depth."""
        self._pub: zenoh.ext.AdvancedPublisher | None = self._declare(self.depth)

    def _declare(self, depth: int) -> zenoh.ext.AdvancedPublisher:
        return zenoh.ext.declare_advanced_publisher(
            self._session,
            self.key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=self._express,
            cache=zenoh.ext.CacheConfig(depth),
            sample_miss_detection=zenoh.ext.MissDetectionConfig(
                heartbeat=HEARTBEAT_S, sporadic_heartbeat=None
            ),
        )

    def put(self, payload: bytes, *, timestamp: zenoh.Timestamp | None = None) -> None:
        pub = self._pub
        if pub is None:
            raise zenoh.ZError(f"publisher on {self.key} undeclared")
        wanted = cache_depth(self.full_depth, len(payload), self.budget_bytes)
        if wanted < self.depth or wanted >= GROW_FACTOR * self.depth:
            pub.undeclare()
            self._pub = None
            self.depth = wanted
            self.resized += 1
            pub = self._pub = self._declare(wanted)
        if timestamp is None:
            pub.put(payload)
        else:
            pub.put(payload, timestamp=timestamp)

    def undeclare(self) -> None:
        """Undeclare the publisher (its cache goes with it). Idempotent."""
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None
