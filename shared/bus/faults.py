"""What a service refused or failed on: counted (in its ``Status``) and logged once per
(key, reason) per interval, so a flood of bad input costs a few log lines, not a log per
message, and never more than the counters' memory."""

from __future__ import annotations

import logging
import time
from collections import Counter

MAX_REASONS = 512  # distinct (key, reason) pairs remembered; the keys and field names of a
# hostile peer are made up, so the table is cleared (and restarts) rather than grows


class FaultLog:
    def __init__(self, log: logging.Logger, counters: Counter, interval_s: float = 10.0):
        self.log, self.counters, self.interval_s = log, counters, interval_s
        self._seen: dict[tuple[str, str], list] = {}  # (key, reason) -> [last log time, n since]

    def note(self, counter: str, key: str, reason: str, message: str,
             exc_info: BaseException | None = None) -> None:
        """Count one fault under ``counter`` and ``counter.reason``; log it unless the same
        (key, reason) was logged less than ``interval_s`` ago (then only count it)."""
        self.counters[counter] += 1
        self.counters[f"{counter}.{reason}"] += 1
        now = time.monotonic()
        seen = self._seen.get((key, reason))
        if seen is not None and now - seen[0] < self.interval_s:
            seen[1] += 1
            return
        if len(self._seen) >= MAX_REASONS:
            self._seen.clear()
        more = f" (and {seen[1]} more like it in {now - seen[0]:.0f} s)" if seen and seen[1] \
            else ""
        self._seen[(key, reason)] = [now, 0]
        self.log.warning("%s on %s: %s%s", counter.replace("_", " "), key, message, more,
                         exc_info=exc_info)
