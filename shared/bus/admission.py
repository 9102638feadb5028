"""Remote queries wait apart from a service's live work, in a queue bounded in count and in
seconds of work, and each is computed only if it can be answered within its deadline.

A zenoh callback ``offer``s a query: it is queued, or refused at once (the caller replies
``busy``) when the queue already holds ``max_queued`` queries or more than ``max_backlog_s``
seconds of estimated work, so no query ever waits longer than about ``max_backlog_s`` and a
flood costs the service a short refusal per query, not a growing queue. The service's loop
takes a query only when no live message waits (``Service``), and before computing it asks
``verdict``: a query whose deadline has passed is dropped uncomputed (its client has given up),
one that cannot finish before its deadline is refused ``busy``, and one estimated to take more
than ``max_query_s`` is refused ``too_large`` (the live loop may wait behind the query being
computed, so no query may hold the service longer than that). While live messages flow, a
pause follows each query so that a live message waits behind a query, on average, at most
``live_delay`` of the time between two live messages (a query of S seconds is in progress
with probability d, the share of time spent on queries, and then holds a live message S/2 on
average: d = 2 live_delay T_live / S, capped at 1); when live messages are rare or absent,
queries get the whole loop. The estimates are learnt from the queries computed so far: seconds
per query, and the pauses the live messages impose now (for the queue, whose queries are not
decoded yet) and, per served key, seconds per unit of the key's cost function
(``Service.serve(cost=...)``).
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

from shared.contract import ContractError

ALPHA = 0.2  # weight of the newest measurement in the running estimates
REPLY_MARGIN_S = 0.02  # a reply must leave this long before the deadline (transfer, decode)
LIVE_WINDOW_S = 1.0  # live messages count as flowing if one came within this long


class Busy(Exception):
    """The service cannot answer this query in time; the message says why."""


@dataclass
class Waiting:
    """A query on its way to the loop, with its monotonic receive time."""

    query: Any
    entry: Any
    received: float


def _ewma(old: float | None, new: float) -> float:
    return new if old is None else old + ALPHA * (new - old)


class QueryQueue:
    def __init__(self, max_queued: int, max_backlog_s: float, max_query_s: float,
                 live_delay: float = 0.1, clock=time.monotonic):
        if max_queued < 1 or not max_backlog_s > 0 or not max_query_s > 0 or not (
                0 < live_delay <= 1):
            raise ValueError("a query queue holds at least one query and some seconds of "
                             "work, a query may take some seconds, and the live delay is a "
                             "share in (0, 1]")
        self.max_queued, self.max_backlog_s, self.clock = max_queued, max_backlog_s, clock
        self.max_query_s, self.live_delay = max_query_s, live_delay
        self._items: deque[Waiting] = deque()
        self._lock = threading.Lock()
        self._per_query_s: float | None = None  # compute time of a query
        self._per_unit_s: dict[str, float] = {}
        self._busy_until = 0.0  # when the query being computed should end (monotonic)
        self._live_gap_s: float | None = None  # between two live messages
        self._last_live = -1e9
        self._next_at = 0.0  # no query starts before (the pause after the last one)
        self.counts: Counter[str] = Counter()

    def __len__(self) -> int:
        return len(self._items)

    def backlog_s(self) -> float:
        """Estimated seconds until a query offered now would start."""
        with self._lock:
            return self._backlog_s(self.clock())

    def _backlog_s(self, now: float) -> float:
        each = (self._per_query_s or 0.0) / self._share(now, self._per_query_s)
        return len(self._items) * each + max(0.0, self._busy_until - now, self._next_at - now)

    def _share(self, now: float, seconds: float | None) -> float:
        """The share of time queries of ``seconds`` each may take now (1: no live messages)."""
        if self._live_gap_s is None or now - self._last_live > LIVE_WINDOW_S or not seconds:
            return 1.0
        return min(1.0, 2 * self.live_delay * self._live_gap_s / seconds)

    def _why_busy(self, now: float, backlog: float) -> str:
        share = self._share(now, self._per_query_s)
        live = (f"; while live messages flow, queries get {share:.0%} of its time"
                if share < 1 else "")
        return (f"about {backlog:.2f} s of queued work ahead (it queues at most "
                f"{self.max_backlog_s:g} s){live}")

    def offer(self, item: Waiting) -> str | None:
        """Queue ``item`` (None) or say why not (the text of the ``busy`` reply)."""
        with self._lock:
            n = len(self._items)
            if n >= self.max_queued:
                self.counts["queries_busy"] += 1
                return f"{n} queries are already waiting (the most this service queues)"
            backlog = self._backlog_s(item.received)
            if backlog > self.max_backlog_s:
                self.counts["queries_busy"] += 1
                return self._why_busy(item.received, backlog)
            self._items.append(item)
            return None

    def overdue(self) -> list[Waiting]:
        """Remove and return the queries that have waited more than twice ``max_backlog_s``
        (the estimates they were admitted by were wrong: refuse them ``busy`` now rather than
        let their clients time out)."""
        with self._lock:
            limit = self.clock() - 2 * self.max_backlog_s
            late = [w for w in self._items if w.received < limit]
            if late:
                self._items = deque(w for w in self._items if w.received >= limit)
                self.counts["queries_busy"] += len(late)
            return late

    def take(self, pause: bool = True) -> Waiting | None:
        """The next query, unless none waits or (``pause``) the pause after the last one is
        not over."""
        with self._lock:
            now = self.clock()
            if not self._items or (pause and now < self._next_at):
                return None
            return self._items.popleft()

    def wait_s(self) -> float:
        """Seconds until a waiting query may start (0: now or none waits)."""
        with self._lock:
            return max(0.0, self._next_at - self.clock()) if self._items else 0.0

    def live(self) -> None:
        """A live message was handled now."""
        with self._lock:
            now = self.clock()
            gap = now - self._last_live
            if gap <= LIVE_WINDOW_S:
                self._live_gap_s = _ewma(self._live_gap_s, gap)
            self._last_live = now

    def estimate_s(self, key: str, units: float) -> float | None:
        """Seconds a query of ``units`` on ``key`` should take (None: nothing measured yet)."""
        per_unit = self._per_unit_s.get(key)
        return None if per_unit is None else per_unit * units

    def verdict(self, key: str, units: float, received: float, timeout_s: float,
                field: str = "") -> str:
        """``"compute"`` or ``"expired"`` (drop it unanswered); raises ``Busy`` or, for a query
        costing more than ``max_query_s`` (``field`` says what to ask less of), ContractError
        ``too_large``. On ``"compute"`` the query counts as being computed until ``finished``."""
        now = self.clock()
        deadline = received + timeout_s - REPLY_MARGIN_S
        if now >= deadline:
            with self._lock:
                self.counts["queries_expired"] += 1
            return "expired"
        estimate = self.estimate_s(key, units) or 0.0
        if estimate > self.max_query_s:
            raise ContractError(field, f"would take about {estimate:.2f} s here, more than "
                                f"the {self.max_query_s:g} s one query may take "
                                "(bus.max_query_s); ask for less", "too_large")
        if now + estimate > deadline:
            with self._lock:
                self.counts["queries_busy"] += 1
            raise Busy(f"it would take about {estimate:.2f} s and {deadline - now:.2f} s are "
                       f"left of its {timeout_s:g} s timeout")
        with self._lock:
            self._busy_until = now + estimate
        return "compute"

    def finished(self, key: str, units: float, seconds: float | None) -> None:
        """A query was computed in ``seconds`` (None: its handler refused it; no measure)."""
        with self._lock:
            self._busy_until = 0.0
            if seconds is None:
                return
            self._per_query_s = _ewma(self._per_query_s, seconds)
            if units > 0:
                self._per_unit_s[key] = _ewma(self._per_unit_s.get(key), seconds / units)
            now = self.clock()  # the pause pays for this query at the share of a typical one
            self._next_at = now + seconds * (1 / self._share(now, self._per_query_s) - 1)

    def snapshot(self) -> dict[str, int]:
        """Counters for the service's status: refusals, expiries, queries waiting now."""
        with self._lock:
            return {**self.counts, "queries_waiting": len(self._items)}
