"""Counting and logging what a process drops, so bad input never passes unnoticed."""

from __future__ import annotations

import logging
from collections import Counter


class DropCounter:
    """Counts dropped samples by reason; logs the first few of each, then every 1000th."""

    def __init__(self, logger: logging.Logger, first: int = 5) -> None:
        self._logger = logger
        self._first = first
        self.counts: Counter[str] = Counter()
        self._total = 0  # read with every telemetry sample: kept, not summed

    def drop(self, reason: str, key: str, detail: str) -> None:
        self._total += 1
        self.counts[reason] += 1
        n = self.counts[reason]
        if n <= self._first or n % 1000 == 0:
            self._logger.warning("dropped sample on %s (%s, #%d): %s", key, reason, n, detail)

    @property
    def total(self) -> int:
        return self._total

    def as_dict(self) -> dict[str, int]:
        return dict(self.counts)
