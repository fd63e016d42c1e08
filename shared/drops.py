"""Dropped inputs: counted per reason, logged once per kind.

A program that drops what it cannot use (a payload that does not decode, a value out
of range) must neither crash nor stay silent, nor flood its log when a sender repeats
the same mistake ten thousand times: each (reason, key) is logged the first time only,
and every drop is counted.
"""

from __future__ import annotations

import logging
from collections import Counter

MAX_KINDS_LOGGED = 1000
"""Past this many distinct kinds, drops are still counted but no longer logged."""


class DropLog:
    """``counts`` per reason; one warning per (reason, key) on ``logger``."""

    def __init__(self, logger: logging.Logger) -> None:
        self.counts: Counter[str] = Counter()
        self._logger = logger
        self._logged: set[tuple[str, str]] = set()

    def drop(self, reason: str, key: str, detail: str = "") -> None:
        self.counts[reason] += 1
        kind = (reason, key)
        if kind not in self._logged and len(self._logged) < MAX_KINDS_LOGGED:
            self._logged.add(kind)
            extra = f": {detail}" if detail else ""
            self._logger.warning(f"dropped a sample on {key} ({reason}){extra}")
