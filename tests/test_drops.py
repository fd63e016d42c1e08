from __future__ import annotations

import logging

import pytest

from shared.drops import MAX_KINDS_LOGGED, DropLog

pytestmark = pytest.mark.pure


def test_counts_every_drop_and_logs_each_kind_once(caplog: pytest.LogCaptureFixture) -> None:
    drops = DropLog(logging.getLogger("rangecover.test"))
    with caplog.at_level(logging.WARNING, logger="rangecover.test"):
        for _ in range(100):
            drops.drop("rssi/decode", "k/a", "bad json")
        drops.drop("rssi/decode", "k/b")
        drops.drop("rssi/range", "k/a")
    assert drops.counts == {"rssi/decode": 101, "rssi/range": 1}
    lines = [r.getMessage() for r in caplog.records]
    assert lines == [
        "dropped a sample on k/a (rssi/decode): bad json",
        "dropped a sample on k/b (rssi/decode)",
        "dropped a sample on k/a (rssi/range)",
    ]


def test_logging_is_bounded_but_counting_is_not(caplog: pytest.LogCaptureFixture) -> None:
    drops = DropLog(logging.getLogger("rangecover.test"))
    with caplog.at_level(logging.WARNING, logger="rangecover.test"):
        for i in range(MAX_KINDS_LOGGED + 50):
            drops.drop("x", f"key{i}")
    assert drops.counts["x"] == MAX_KINDS_LOGGED + 50
    assert len(caplog.records) == MAX_KINDS_LOGGED
