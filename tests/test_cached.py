"""Cached publishers bounded in bytes (shared/cached.py): the depth per payload size, and
what a late subscriber fetches from the cache of a real Zenoh publisher."""

from __future__ import annotations

import random
import time

import pytest
import zenoh
import zenoh.ext

from shared.cached import SAMPLE_OVERHEAD_BYTES, CachedPublisher, cache_depth
from shared.session import ZenohOptions, open_session


def test_the_depth_keeps_the_bytes_within_the_budget() -> None:
    rng = random.Random(11)
    for _ in range(2000):
        full = rng.randint(1, 50_000)
        size = rng.randint(0, 1 << 20)
        budget = rng.randint(1, 1 << 26)
        depth = cache_depth(full, size, budget)
        assert 1 <= depth <= full
        assert depth == 1 or depth * (size + SAMPLE_OVERHEAD_BYTES) <= budget
        # As deep as the budget allows, to within the power-of-two rounding of the size.
        assert depth == full or (depth + 1) * (2 * size + 2 + SAMPLE_OVERHEAD_BYTES) > budget


def test_small_payloads_keep_the_full_depth() -> None:
    # The drone's state at time scale 10 for 60 s: 6 000 samples of ≈ 0.7 KB in 32 MiB.
    assert cache_depth(6000, 700, 32 << 20) == 6000
    # An estimate of 2 000 beacons (≈ 386 KB) keeps a few dozen.
    assert cache_depth(6000, 386_110, 32 << 20) == (32 << 20) // ((1 << 19) + 256)


def _fetch_history(session: zenoh.Session, key: str) -> list[bytes]:
    """What a late advanced subscriber fetches from the publishers' caches on ``key``."""
    got: list[bytes] = []
    sub = zenoh.ext.declare_advanced_subscriber(
        session,
        key,
        zenoh.handlers.FifoChannel(1 << 12),
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
    )
    try:
        deadline = time.monotonic() + 3.0
        quiet_since = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - quiet_since < 0.5:
            sample = sub.try_recv()
            if sample is None:
                time.sleep(0.01)
                continue
            got.append(sample.payload.to_bytes())
            quiet_since = time.monotonic()
    finally:
        sub.undeclare()
    return got


@pytest.mark.timeout(30)
def test_large_payloads_shrink_the_cache_and_small_ones_grow_it_back() -> None:
    key = "rangecover/cachetest/drone/d1/estimate"
    budget = 64 * 1024
    with open_session(ZenohOptions()) as session:
        pub = CachedPublisher(session, key, depth=100, budget_bytes=budget, express=True)
        try:
            for i in range(100):
                pub.put(f"small {i}".encode())
            assert pub.depth == 100 and pub.resized == 0
            big = [bytes([i]) * 10_000 for i in range(20)]
            for payload in big:
                pub.put(payload)
            assert pub.depth == budget // (16_384 + SAMPLE_OVERHEAD_BYTES) == 3
            assert pub.resized == 1
            # The cache holds the newest big ones only, nothing of the small ones.
            assert _fetch_history(session, key) == big[-3:]
            for i in range(10):
                pub.put(f"small again {i}".encode())
            assert pub.depth == 100 and pub.resized == 2
            assert _fetch_history(session, key) == [f"small again {i}".encode() for i in range(10)]
        finally:
            pub.undeclare()
