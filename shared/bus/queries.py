"""The query side of the service skeleton (``Service`` inherits it).

``serve`` declares a queryable whose queries do not share the inbox with the live messages:
each waits in the service's ``QueryQueue`` (``shared.bus.admission``), bounded in count
(``bus.query_queue``) and in seconds of estimated work (``bus.query_backlog_s``), or is
refused ``busy`` at once on the zenoh thread that received it. The loop serves one query only
when no live message waits (``Service.process``); before computing it, a query whose client has
given up (``timeout_s``, else ``bus.query_timeout_s``, since it arrived) is dropped uncomputed,
one that cannot be answered in time is refused ``busy``, and one estimated to take longer than
``bus.max_query_s`` is refused ``too_large``. Every decoding fault and handler exception is
contained and counted as for messages.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from shared.bus.admission import Busy, QueryQueue, Waiting
from shared.config import BusConfig, ConfigError
from shared.contract import ContractError, Known, decode, encode, keys
from shared.contract import messages as m

log = logging.getLogger("saguri.service")


def query_queue(bus: BusConfig) -> QueryQueue:
    try:
        return QueryQueue(bus.query_queue, bus.query_backlog_s, bus.max_query_s,
                          bus.query_live_delay)
    except ValueError as e:
        raise ConfigError(f"bus.query_queue, bus.query_backlog_s, bus.max_query_s, "
                          f"bus.query_live_delay: {e}") from None


class QueryServing:
    """``serve`` and what it needs; the rest (``own``, ``_handle``, ``_wake``, ``header``,
    ``faults``, ``counters``, ``cfg``) is the ``Service``'s."""

    queries: QueryQueue

    def serve(self, key: str, query_type: type[m.Message], reply_type: type[m._Reply],
              handler: Callable[[Any], m._Reply],
              known: Known | Callable[[], Known | None] | None = None,
              cost: Callable[[Any], tuple[float, str]] | None = None,
              record: bool = False) -> None:
        """``handler(query) -> reply`` runs on the loop when no live message waits. Every
        query gets at most one reply: the handler's, or an error reply (bad input names the
        field; a handler exception is an ``internal`` error; ``busy`` when the queue is full
        or the query cannot be answered within its ``timeout_s``; ``too_large`` beyond
        ``bus.max_query_s``); then it is dropped. One whose timeout has passed is dropped
        unanswered and uncomputed. ``cost(query) -> (units, field)``: its work in units of
        which the time is learnt (default 1 per query), and the field to name when it is
        too much. The service keeps serving. ``record``: each query the loop answers (not
        those refused busy on arrival) and its reply are also published as a ``ServedQuery``
        (``keys.served``)."""
        entry = (query_type, reply_type, handler, known, keys.parse(key).kind if record else "")
        self.own(self.bus.serve(key, lambda q: self._admit(q, (entry, cost, key))))

    def _admit(self, query, served) -> None:
        """On a zenoh thread: queue the query, or refuse it ``busy`` right here."""
        why = self.queries.offer(Waiting(query, served, time.monotonic()))
        if why is None:
            self._wake()
            return
        try:
            query.reply(encode(self._error(served[0][1], "busy", why)))
        finally:
            query.drop()

    def _error(self, reply_type: type[m._Reply], code: str, why: str, field: str = ""):
        if code == "busy":
            why = f"{self.source} is busy: {why}; try again later or another replica"
        return reply_type(header=self.header(), error=m.ErrorInfo(code=code, field=field,
                                                                  message=why))

    def _on_query(self, query, entry, in_time=None) -> None:
        """``in_time(msg)``: None to drop the query uncomputed (expired), else the callable to
        call with the seconds its handler took (None if it raised); raises ``Busy`` to refuse
        it."""
        query_type, reply_type, handler, known, served = entry
        msg = None
        try:
            try:
                msg = decode(query.payload, query_type, self._known(known),
                             self._limit(query.key))
                self._check_robot(msg)
                hdr = msg.header
                took = in_time(msg) if in_time is not None else None
                if in_time is not None and took is None:
                    return  # its client has given up: dropped, never computed
                t0, seconds = time.perf_counter(), None
                try:
                    reply = handler(msg)
                    seconds = time.perf_counter() - t0
                finally:
                    if took is not None:
                        took(seconds)
                if not isinstance(reply, reply_type):
                    raise TypeError(f"handler returned {type(reply).__name__}, "
                                    f"not {reply_type.__name__}")
                reply.header = self.header(hdr.episode, hdr.step)
                self.counters["queries_ok"] += 1
            except Busy as e:
                reply = self._error(reply_type, "busy", str(e))
            except ContractError as e:
                self.faults.note("queries_rejected", query.key, e.code, str(e))
                reply = self._error(reply_type, e.code, str(e), e.field)
            except Exception as e:  # noqa: BLE001 - a handler bug: an internal error reply
                self.faults.note("queries_failed", query.key, type(e).__name__,
                                 f"query handler failed: {type(e).__name__}: {e}", e)
                reply = self._error(reply_type, "internal", f"{type(e).__name__}: {e}")
            query.reply(encode(reply))
        finally:
            query.drop()  # whatever happened (else its caller waits for the timeout)
        if served:
            self.publish(keys.served(self.robot, served), m.ServedQuery(
                header=self.header(reply.header.episode, reply.header.step), kind=served,
                reply=reply, query=msg, client=msg.header.source if msg else ""))

    def _serve_query(self) -> bool:
        """Handle the next queued query, if any (and refuse those waiting too long)."""
        for late in self.queries.overdue():
            self._refuse(late, "it waited longer than this service's estimate; the queue is "
                               "behind")
        waiting = self.queries.take()
        if waiting is None:
            return False
        entry, cost, key = waiting.entry  # the served key: one estimate per queryable

        def in_time(msg):
            units, field = cost(msg) if cost is not None else (1.0, "")
            timeout = getattr(msg, "timeout_s", None) or self.cfg.bus.query_timeout_s
            if self.queries.verdict(key, units, waiting.received, timeout, field) == "expired":
                return None
            return lambda seconds: self.queries.finished(key, units, seconds)

        self._handle(("query", waiting.query, entry, in_time))
        return True

    def _refuse_waiting(self) -> None:
        """At the end: every query still queued gets ``busy`` (else its client waits)."""
        while (waiting := self.queries.take(pause=False)) is not None:
            self._refuse(waiting, "the service is stopping")

    def _refuse(self, waiting: Waiting, why: str) -> None:
        try:
            waiting.query.reply(encode(self._error(waiting.entry[0][1], "busy", why)))
        except Exception as e:  # noqa: BLE001 - e.g. the session is closing
            log.debug("could not refuse a query: %s", e)
        finally:
            waiting.query.drop()
