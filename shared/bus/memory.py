"""``MemoryBus``: the bus interface in one process, for fast unit tests of services.

Same semantics as ``ZenohBus`` where services can tell: key-expression matching (zenoh's, as
``keys.intersects``), a query with no queryable fails at once, a query waits for every matched
queryable to drop it or for its timeout, liveliness tokens appear and vanish. Callbacks run
on the publishing thread (a service's callbacks only enqueue, so that is safe).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from shared.bus.base import QueryError
from shared.contract.keys import intersects


class _Handle:
    def __init__(self, registry: list, item):
        self._registry, self._item = registry, item

    def undeclare(self) -> None:
        if self._item in self._registry:
            self._registry.remove(self._item)


class _MemQuery:
    def __init__(self, key: str, payload: bytes, pending: _Pending):
        self.key, self.payload, self._pending = key, payload, pending
        self._dropped = False

    def reply(self, payload: bytes) -> None:
        if self._dropped:
            raise RuntimeError("query already dropped")
        self._pending.add(payload)

    def drop(self) -> None:
        if not self._dropped:
            self._dropped = True
            self._pending.done()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.drop()


class _Pending:
    def __init__(self, n: int):
        self.replies: list[bytes] = []
        self._open = n
        self._cond = threading.Condition()

    def add(self, payload: bytes) -> None:
        with self._cond:
            self.replies.append(payload)

    def done(self) -> None:
        with self._cond:
            self._open -= 1
            self._cond.notify_all()

    def wait(self, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self._open <= 0, timeout)


class MemoryBus:
    def __init__(self):
        self._subs: list[tuple[str, Callable]] = []
        self._queryables: list[tuple[str, Callable]] = []
        self._tokens: list[str] = []
        self._watchers: list[tuple[str, Callable]] = []
        self.published: list[tuple[str, bytes]] = []  # every publication, for assertions
        self._lock = threading.RLock()

    def __enter__(self) -> MemoryBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def publish(self, key: str, payload: bytes) -> None:
        with self._lock:
            self.published.append((key, payload))
            targets = [cb for expr, cb in self._subs if intersects(expr, key)]
        for cb in targets:
            cb(key, payload)

    def subscribe(self, key_expr: str, callback):
        item = (key_expr, callback)
        self._subs.append(item)
        return _Handle(self._subs, item)

    def serve(self, key: str, callback):
        item = (key, callback)
        self._queryables.append(item)
        return _Handle(self._queryables, item)

    def query(self, key: str, payload: bytes, timeout: float) -> list[bytes]:
        if not timeout or timeout <= 0:
            raise ValueError("every query needs a positive timeout")
        targets = [(k, cb) for k, cb in self._queryables if intersects(k, key)]
        if not targets:
            raise QueryError(f"{key}: no queryable answered (nothing serves this key; "
                             "is its service running?) after 0 ms", "unavailable")
        pending = _Pending(len(targets))
        t0 = time.monotonic()
        for k, cb in targets:
            cb(_MemQuery(k, payload, pending))
        finished = pending.wait(timeout)
        if pending.replies:
            return list(pending.replies)
        if finished:
            raise QueryError(f"{key}: the queryable sent no reply after "
                             f"{(time.monotonic() - t0) * 1e3:.0f} ms", "unavailable")
        raise QueryError(f"{key}: no reply within the {timeout:g} s timeout", "timeout")

    def token(self, key: str):
        self._tokens.append(key)
        self._notify(key, True)
        bus = self

        class _Token:
            def undeclare(self_inner) -> None:
                if key in bus._tokens:
                    bus._tokens.remove(key)
                    bus._notify(key, False)

        return _Token()

    def _notify(self, key: str, alive: bool) -> None:
        for expr, cb in list(self._watchers):
            if intersects(expr, key):
                cb(key, alive)

    def watch_alive(self, key_expr: str, callback):
        item = (key_expr, callback)
        self._watchers.append(item)
        for key in list(self._tokens):
            if intersects(key_expr, key):
                callback(key, True)
        return _Handle(self._watchers, item)

    def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        return sorted(k for k in self._tokens if intersects(key_expr, k))

    def close(self) -> None:
        self._subs.clear()
        self._queryables.clear()
        self._watchers.clear()
        self._tokens.clear()
