"""``ZenohBus``: the bus interface on a zenoh session (opened from ``BusConfig``).

The stream keys (``KeySpec.cache`` > 0: raw, features, belief, decision, episode) use zenoh's
advanced publisher and subscriber (``zenoh.ext``): each publisher keeps its last ``cache``
publications and announces its sequence number every ``HEARTBEAT_S``; a subscriber that sees a
gap (a router restart, a dropped link) asks the publisher's cache for what it missed and
delivers everything in order. What the cache no longer holds (a longer outage) is counted
(``missed``, ``missed_samples`` in a service's status) and logged with the count.
"""

from __future__ import annotations

import logging
import re
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable

import zenoh
from zenoh import ext

from shared.bus.base import QueryError
from shared.bus.zconfig import put_options, zenoh_config, zenoh_message
from shared.config import BusConfig
from shared.contract import keys

log = logging.getLogger("saguri.bus")
MAX_PUBLISHERS = 256  # declared publishers kept per session (keys can come from messages, e.g.
# features/<modality>: a stream of made-up names must not grow them without end)
HEARTBEAT_S = 0.5  # how often a stream publisher announces its last sequence number
MISS_LOG_S = 10.0  # at most one log line per key expression per this long
_STREAMS = [zenoh.KeyExpr(re.sub(r"<[^>]+>", "*", s.pattern)) for s in keys.KEYS if s.cache]


def _cache(key: str) -> int:
    try:
        return keys.parse(key).spec.cache
    except keys.KeyExprError:
        return 0


def is_stream(key_expr: str) -> bool:
    """Whether ``key_expr`` takes in any stream key (recovered publications)."""
    try:
        ke = zenoh.KeyExpr(key_expr)
    except zenoh.ZError:
        return False
    return any(ke.intersects(s) for s in _STREAMS)


class _Recovering:
    """An advanced subscriber and its miss listener, undeclared together."""

    def __init__(self, sub, listener):
        self._sub, self._listener = sub, listener

    def undeclare(self) -> None:
        self._listener.undeclare()
        self._sub.undeclare()


class _Query:
    """A received query, safe to keep after the callback returns; reply then ``drop``."""

    __slots__ = ("_query", "_key", "key", "payload")

    def __init__(self, query: zenoh.Query, serve_key: str):
        self._query = query
        self._key = serve_key
        self.key = str(query.key_expr)
        self.payload = query.payload.to_bytes() if query.payload is not None else b""

    def reply(self, payload: bytes) -> None:
        self._query.reply(self._key, payload)

    def drop(self) -> None:
        self._query.drop()


def _accepts(endpoint: str, timeout: float = 0.5) -> bool | None:
    """Whether a TCP connection to a tcp/tls/ws endpoint's address succeeds (None: cannot
    tell for this protocol)."""
    protocol, _, address = endpoint.partition("/")
    host, _, port = address.split("?")[0].split("#")[0].rpartition(":")
    if protocol not in ("tcp", "tls", "ws") or not port.isdigit():
        return None
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def open_failure(bus: BusConfig, error: str) -> str:
    """One line saying why a session did not open. Zenoh reports a refused TLS session (no
    client certificate, one from another CA) exactly like an absent router -- "Unable to
    connect", or "Timeout!" with a connect timeout -- so a plain TCP connection to the
    endpoint tells the two apart."""
    detail = zenoh_message(error)
    if bus.mode == "router":
        hint = (" (another process, e.g. a router, listens there)"
                if "Address already in use" in error else "")
        return (f"cannot listen on {', '.join(bus.listen) or 'zenoh defaults'}{hint}: "
                f"{detail}")
    reasons = []
    for endpoint in bus.connect:
        accepts = _accepts(endpoint)
        if accepts is False:
            reasons.append(f"no router reachable at {endpoint}: nothing accepts connections "
                           "there (is the router running? is the address right?)")
        elif endpoint.startswith("tls/"):
            why = "it accepts connections, so" if accepts else "if something listens there,"
            reasons.append(f"no router answered at {endpoint} over TLS: {why} the TLS session "
                           "was refused; check the certificate/CA (transport/link/tls/"
                           "root_ca_certificate, connect_certificate, connect_private_key) or "
                           "the address")
        else:
            reasons.append(f"no router answered at {endpoint} (something accepts connections "
                           "there: is it a zenoh router? a TLS endpoint needs tls/)")
    return "; ".join(reasons or ["no router endpoint"]) + f" (zenoh: {detail})"


class ZenohBus:
    def __init__(self, session: zenoh.Session):
        self.session = session
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._matchers: dict[str, zenoh.Publisher] = {}  # matching status of stream keys
        self._lock = threading.Lock()
        self.missed: Counter[str] = Counter()  # key expression -> publications lost for good
        self._miss_logged: dict[str, float] = {}

    @classmethod
    def open(cls, bus: BusConfig) -> ZenohBus:
        try:
            return cls(zenoh.open(zenoh_config(bus)))
        except zenoh.ZError as e:
            raise QueryError(open_failure(bus, str(e))) from None

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _publisher(self, key: str) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            with self._lock:
                pub = self._publishers.get(key)
                if pub is None:
                    if len(self._publishers) >= MAX_PUBLISHERS:  # the oldest goes
                        oldest = next(iter(self._publishers))
                        self._publishers.pop(oldest).undeclare()
                    pub = self._publishers[key] = self._declare_publisher(key)
        return pub

    def _declare_publisher(self, key: str):
        opts = put_options(key)
        cache = _cache(key)
        if not cache:
            return self.session.declare_publisher(key, **opts)
        return ext.declare_advanced_publisher(
            self.session, key, **opts,
            cache=ext.CacheConfig(cache, replies_config=ext.RepliesConfig(**opts)),
            sample_miss_detection=ext.MissDetectionConfig(heartbeat=HEARTBEAT_S))

    def _matcher(self, key: str):
        """A publisher whose matching status can be read (advanced ones have none)."""
        pub = self._publisher(key)
        if hasattr(pub, "matching_status"):
            return pub
        with self._lock:
            if key not in self._matchers:
                self._matchers[key] = self.session.declare_publisher(key, **put_options(key))
            return self._matchers[key]

    def publish(self, key: str, payload: bytes) -> None:
        self._publisher(key).put(payload)

    def wait_matching(self, keys, timeout: float) -> set[str]:
        """Declare publishers on ``keys`` and wait (at most ``timeout`` s) until each has a
        matching subscriber. A new session learns the subscribers from the router
        asynchronously, and a publisher drops what no known subscriber matches, so a session
        that publishes right after opening must wait. Returns the keys still unmatched."""
        pubs = {key: self._matcher(key) for key in keys}
        deadline = time.monotonic() + timeout
        while True:
            waiting = {k for k, p in pubs.items() if not p.matching_status.matching}
            if not waiting or time.monotonic() >= deadline:
                return waiting
            time.sleep(0.01)

    def subscribe(self, key_expr: str, callback: Callable[[str, bytes], None]):
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        if not is_stream(key_expr):
            return self.session.declare_subscriber(key_expr, on_sample)
        sub = ext.declare_advanced_subscriber(self.session, key_expr, on_sample,
                                              recovery=ext.RecoveryConfig(heartbeat=True))
        return _Recovering(sub, sub.sample_miss_listener(
            lambda miss: self._on_miss(key_expr, str(miss.source), miss.nb)))

    def _on_miss(self, key_expr: str, source: str, n: int) -> None:
        with self._lock:
            self.missed[key_expr] += n
            total = self.missed[key_expr]
            now = time.monotonic()
            if now - self._miss_logged.get(key_expr, -MISS_LOG_S) < MISS_LOG_S:
                return
            self._miss_logged[key_expr] = now
        log.warning("%d publication(s) on %s lost for good (%d so far): published by %s "
                    "while this session was cut off for longer than its cache covers",
                    n, key_expr, total, source)

    def serve(self, key: str, callback):
        return self.session.declare_queryable(key, lambda q: callback(_Query(q, key)),
                                              complete=True)

    def query(self, key: str, payload: bytes, timeout: float) -> list[bytes]:
        """All ok replies to one query. Raises ``QueryError`` when there is none, saying
        whether nobody serves ``key`` (answered at once) or the timeout passed."""
        if not timeout or timeout <= 0:
            raise ValueError("every query needs a positive timeout")
        t0 = time.monotonic()
        opts = {}
        try:
            opts = {"priority": put_options(key)["priority"]}
        except keys.KeyExprError:
            pass
        # One server per query: of several replicas serving the key, zenoh routes it to one
        # (BEST_MATCHING; ALL would compute it on every replica), and its reply is delivered
        # as it comes (NONE: nothing is held back to consolidate replicas' replies).
        replies = self.session.get(key, payload=payload, timeout=timeout,
                                   target=zenoh.QueryTarget.BEST_MATCHING,
                                   consolidation=zenoh.ConsolidationMode.NONE, **opts)
        out, errors = [], []
        for reply in replies:
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
            else:
                text = reply.err.payload.to_bytes().decode("utf-8", "replace")
                if text != "Timeout":  # zenoh's own note that the timeout passed
                    errors.append(text)
        if out:
            return out
        elapsed = time.monotonic() - t0
        if errors:
            raise QueryError(f"{key}: error reply: {errors[0]}", "error")
        if elapsed < timeout * 0.9:
            raise QueryError(f"{key}: no queryable answered (nothing serves this key; "
                             f"is its service running?) after {elapsed * 1e3:.0f} ms",
                             "unavailable")
        raise QueryError(f"{key}: no reply within the {timeout:g} s timeout", "timeout")

    def token(self, key: str):
        return self.session.liveliness().declare_token(key)

    def watch_alive(self, key_expr: str, callback: Callable[[str, bool], None]):
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        return self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)

    def alive(self, key_expr: str, timeout: float = 1.0) -> list[str]:
        replies = self.session.liveliness().get(key_expr, timeout=timeout)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

    def close(self) -> None:
        for pub in [*self._publishers.values(), *self._matchers.values()]:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        self._publishers.clear()
        self._matchers.clear()
        if not self.session.is_closed():
            self.session.close()
