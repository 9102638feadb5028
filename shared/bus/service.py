"""The service skeleton: every bus process is a ``Service`` subclass.

Zenoh callbacks only put (key, payload) on a bounded inbox, or a query on the bounded query
queue (``shared.bus.admission``: refused ``busy`` at once when full); ``run`` opens the
session (context manager), calls ``setup`` (declare subscriptions/queryables), declares the
liveliness token ``alive/<service>/<instance>`` once ready, then loops: decode + validate
each inbox item and call its handler, and only when no live message waits, one query; call
``tick``, publish the heartbeat ``Status``. So the live loop never waits behind queued
queries, at most behind the one being computed (``bus.max_query_s``).
SIGINT/SIGTERM end the loop; the token, declarations and session are released; exit code 0.

The hooks a service uses: ``subscribe`` (typed, validated messages), ``serve`` (queries, one
reply each), ``subscribe_raw`` (the payload bytes with their receive time, e.g. to record
them), ``own`` (any other declaration, released with the rest), ``drain`` (handle what is
still queued, e.g. before closing a file).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from contextlib import nullcontext
from typing import Any, ClassVar

from shared.bus.base import Bus, Handle
from shared.bus.client import request
from shared.bus.faults import FaultLog
from shared.bus.process import install_signals, open_bus, versions
from shared.bus.queries import QueryServing, query_queue
from shared.bus.zconfig import instance_name
from shared.config import ConfigError, ServiceConfig
from shared.contract import ContractError, Known, decode, encode, keys
from shared.contract import messages as m

__all__ = ["Service", "request", "versions"]
log = logging.getLogger("saguri.service")
_WAKE = object()


class Service(QueryServing):
    name: ClassVar[str] = ""  # the <service> key chunk, e.g. "planner"
    config_class: ClassVar[type] = ServiceConfig
    tick_s: ClassVar[float] = 0.05  # upper bound between two ``tick`` calls

    def __init__(self, cfg: Any, bus: Bus | None = None, inbox_size: int | None = None):
        """``inbox_size``: messages buffered between the bus and the loop
        (``bus.queue_size`` unless given)."""
        keys.chunk(self.name, "service name")
        self.cfg = cfg
        self.robot = keys.chunk(cfg.bus.robot, "robot")
        self.instance = instance_name(cfg.bus)
        self.source = f"{self.name}/{self.instance}"
        self.bus: Bus | None = bus
        self.inbox: queue.Queue = queue.Queue(maxsize=inbox_size or cfg.bus.queue_size)
        self.counters: Counter[str] = Counter()
        self.model_id = ""
        self.state = "starting"
        self._seq: Counter[str] = Counter()
        self._handles: list = []
        self._raw_lock = threading.Lock()
        try:
            self.limits = keys.payload_limits(cfg.bus.max_payload_kb)
        except keys.KeyExprError as e:
            raise ConfigError(f"bus.max_payload_kb.{e.field}: {e.detail}") from None
        self.faults = FaultLog(log, self.counters)
        self.queries = query_queue(cfg.bus)
        self._stop = threading.Event()
        self._t0 = time.monotonic()

    # -- to override -------------------------------------------------------------------------
    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Refuse (``ConfigError`` naming the key) what this service cannot run with; called
        when the configuration has loaded, before any connection (``service_main``)."""

    def setup(self) -> None:
        """Declare subscriptions and queryables (``subscribe``/``serve``), load models."""

    def tick(self) -> None:
        """Periodic work on the loop thread (at least every ``tick_s``)."""

    def teardown(self) -> None:
        """Release what ``setup`` acquired (declarations are released by the skeleton)."""

    # -- helpers -----------------------------------------------------------------------------
    def header(self, episode: int = 0, step: int = 0) -> m.Header:
        return m.header(self.robot, self.source, episode, step)

    def _enqueue(self, item) -> None:
        try:
            self.inbox.put_nowait(item)
        except queue.Full:
            self.counters["inbox_overflow"] += 1  # never block a zenoh thread

    def _enqueue_sample(self, key: str, payload: bytes, item) -> None:
        """A publication over its key's limit is not queued (its bytes could fill memory):
        only a note of it, refused on the loop."""
        limit = self._limit(key)
        self._enqueue(item if len(payload) <= limit else ("too_large", key, len(payload), limit))

    def subscribe(self, key_expr: str, msg_type: type[m.Message],
                  handler: Callable[[Any, str], None],
                  known: Known | Callable[[], Known | None] | None = None) -> None:
        """``handler(msg, key)`` runs on the loop for each valid message of this robot;
        invalid ones (over the key's size limit, undecodable, off-contract, naming another
        robot) are counted (``rejected``) and logged, never passed on."""
        entry = (msg_type, handler, known)
        self.own(self.bus.subscribe(key_expr, lambda key, payload: self._enqueue_sample(
            key, payload, ("sample", key, payload, entry))))

    def subscribe_raw(self, key_expr: str, handler: Callable[[str, bytes, int], None],
                      inline: bool = False) -> None:
        """``handler(key, payload, t_ns)`` runs on the loop for every publication on
        ``key_expr`` within its key's size limit, undecoded; ``t_ns`` is the receive time (ns
        since the epoch), and the handler sees the publications in receive-time order.
        ``inline``: it runs on the bus's delivery thread instead, one publication at a time,
        so nothing waits in the inbox between the bus and the handler (a recorder that is
        killed has nothing queued); it must be quick and guard what it shares with the loop.
        Over-limit payloads and handler exceptions are counted and logged as on the loop."""
        def on_sample(key: str, payload: bytes) -> None:
            with self._raw_lock:  # zenoh threads: stamp and enqueue (or handle) in one order
                item = ("raw", key, payload, time.time_ns(), handler)
                if not inline:
                    self._enqueue_sample(key, payload, item)
                elif len(payload) > (limit := self._limit(key)):
                    self._handle(("too_large", key, len(payload), limit))
                else:
                    self._handle(item)

        self.own(self.bus.subscribe(key_expr, on_sample))

    def own(self, handle: Handle) -> Handle:
        """Release ``handle`` (anything with ``undeclare``) with the service's declarations."""
        self._handles.append(handle)
        return handle

    def publish(self, key: str, msg: m.Message) -> None:
        """Publish ``msg`` on ``key``; stamps the header's per-key ``seq`` and ``stamp_ns``."""
        msg.header.seq = self._seq[key]
        msg.header.stamp_ns = time.time_ns()
        self._seq[key] += 1
        self.bus.publish(key, encode(msg))
        self.counters[f"sent.{keys.parse(key).kind}"] += 1

    def request(self, key: str, msg: m.Message, reply_type: type[m._Reply],
                timeout: float | None = None, known: Known | None = None):
        """One query (with an explicit timeout: ``bus.query_timeout_s`` unless given) -> the
        first reply. Raises ``QueryError`` if nobody answers or the reply is an error."""
        return request(self.bus, key, msg, reply_type,
                       timeout or self.cfg.bus.query_timeout_s, known, self.limits)

    def stop(self) -> None:
        self._stop.set()
        self._wake()

    def _wake(self) -> None:
        try:
            self.inbox.put_nowait(_WAKE)
        except queue.Full:
            pass  # the loop has work anyway

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # -- the loop ----------------------------------------------------------------------------
    def _known(self, known):
        return known() if callable(known) else known

    def _handle(self, item) -> None:
        """One inbox item. Whatever its bytes hold and whatever a handler raises, the loop
        goes on: each fault is counted (``Status.counters``) and logged by ``faults``."""
        if item is _WAKE:
            return
        kind, key = item[0], item[1] if item[0] != "query" else item[1].key
        if kind != "query":
            self.queries.live()
        try:
            if kind == "too_large":
                raise ContractError("", f"payload of {item[2]} bytes exceeds the "
                                    f"{item[3]} bytes allowed on this key", "too_large")
            if kind == "raw":
                _, key, payload, t_ns, handler = item
                self._run_handler(handler, key, key, payload, t_ns)
            elif kind == "sample":
                self._on_sample(*item[1:])
            else:
                self._on_query(*item[1:])
        except ContractError as e:
            self.faults.note("rejected", key, e.code, str(e))
        except Exception as e:  # noqa: BLE001 - the skeleton's last line of defence
            self.faults.note("handler_errors", key, type(e).__name__, f"{e!r}", e)

    def _run_handler(self, handler, key: str, *args) -> None:
        try:
            handler(*args)
        except ContractError as e:  # valid on the wire, but not for this service's world
            self.faults.note("rejected", key, e.code, str(e))
        except Exception as e:  # noqa: BLE001 - a handler bug costs one message, not the service
            self.faults.note("handler_errors", key, type(e).__name__,
                             f"handler failed: {type(e).__name__}: {e}", e)

    def _on_sample(self, key: str, payload: bytes, entry) -> None:
        msg_type, handler, known = entry
        msg = decode(payload, msg_type, self._known(known), self._limit(key))
        self._check_robot(msg)
        self.counters[f"received.{keys.kind_of(key)}"] += 1
        self._run_handler(handler, key, msg, key)

    def _limit(self, key: str) -> int:
        return self.limits.get(keys.kind_of(key), keys.OFF_CONTRACT_KB * 1024)

    def _check_robot(self, msg: m.Message) -> None:
        if msg.header.robot != self.robot:
            raise ContractError("header.robot", f"names robot {msg.header.robot!r}; this "
                                f"is robot {self.robot!r}", "wrong_robot")

    def _tick(self) -> None:
        try:
            self.tick()
        except Exception as e:  # noqa: BLE001 - e.g. a fetched reply it could not use
            self.faults.note("tick_errors", self.source, type(e).__name__,
                             f"tick failed: {type(e).__name__}: {e}", e)

    def heartbeat(self) -> None:
        counters = dict(self.counters)
        missed = sum(dict(getattr(self.bus, "missed", {})).values())  # lost for good (zbus)
        if missed:
            counters["missed_samples"] = missed
        self.publish(keys.status(self.robot, self.name), m.Status(
            header=self.header(), service=self.name, instance=self.instance, state=self.state,
            uptime_s=time.monotonic() - self._t0,
            counters=counters | self.queries.snapshot(),
            versions=versions(), model_id=self.model_id))

    def process(self, timeout: float = 0.0) -> bool:
        """Handle one live message or, if none waits, one query; else wait up to ``timeout``
        for a message. False if there was nothing to do."""
        try:
            item = self.inbox.get_nowait()
        except queue.Empty:
            if self._serve_query():
                return True
            pause = self.queries.wait_s()  # a query waits for the pause after the last one
            wait = min(timeout, pause) if pause > 0 else timeout
            try:
                item = self.inbox.get(timeout=wait) if wait > 0 else None
            except queue.Empty:
                item = None
            if item is None:
                return False
        self._handle(item)  # _WAKE (a query came): the next call serves it, after live ones
        return True

    def drain(self) -> int:
        """Handle every item still in the inbox now; how many there were."""
        n = 0
        while self.process():
            n += 1
        return n

    def run(self) -> int:
        restore = install_signals(self.stop)
        try:
            opener = nullcontext(self.bus) if self.bus is not None else open_bus(self.cfg.bus)
            with opener as bus:
                self.bus = bus
                self._serve_forever()
        finally:
            restore()
        return 0

    def _serve_forever(self) -> None:
        try:
            self.setup()
            token = self.bus.token(keys.alive(self.robot, self.name, self.instance))
            self.state = "running"
            log.info("%s ready (robot %s)", self.source, self.robot)
            period = self.cfg.bus.heartbeat_s
            next_beat = time.monotonic()
            try:
                while not self._stop.is_set():
                    now = time.monotonic()
                    if now >= next_beat:
                        self.heartbeat()
                        next_beat = now + period
                    self.process(timeout=max(0.001, min(self.tick_s, next_beat - now)))
                    self._tick()
                self.state = "stopping"
                self.heartbeat()
            finally:
                token.undeclare()
        finally:
            for h in self._handles:
                h.undeclare()
            self._handles.clear()
            self._refuse_waiting()
            self.teardown()
            log.info("%s stopped", self.source)
