"""Stream keys survive a router restart: a real router SIGKILLed while a publisher keeps
publishing and started again on the same port; the subscriber gets every publication once, in
order, when the outage fits the publisher's cache, and counts what it lost when it does not."""

from __future__ import annotations

import signal
import threading

import pytest
from bus_fixtures import ROBOT, bus_config, free_port, wait_until

from shared.bus.zbus import ZenohBus
from shared.contract import keys

pytestmark = pytest.mark.integration
KEY = keys.decision(ROBOT)
CACHE = keys.BY_KIND["decision"].cache


class Publisher(threading.Thread):
    """Publishes 0, 1, 2, ... on KEY every 10 ms until stopped; ``limit`` holds it back at
    that count (so an outage sees a known number of publications)."""

    def __init__(self, bus):
        super().__init__(daemon=True)
        self.bus, self.sent, self.limit, self.halt = bus, 0, None, threading.Event()

    def run(self) -> None:
        while not self.halt.is_set():
            if self.limit is None or self.sent < self.limit:
                self.bus.publish(KEY, str(self.sent).encode())
                self.sent += 1
            self.halt.wait(0.01)


def outage(start_router, n_during: int):
    """Publish through a router that is killed, stays down while ``n_during`` publications
    are made, and comes back on the same port; (what arrived, what was sent, the receiver)."""
    port = free_port()
    endpoint, router = start_router(port)
    got: list[int] = []
    sub_bus = ZenohBus.open(bus_config(endpoint))
    pub_bus = ZenohBus.open(bus_config(endpoint))
    try:
        sub_bus.subscribe(KEY, lambda k, p: got.append(int(p)))
        assert not pub_bus.wait_matching([KEY], 30)
        pub = Publisher(pub_bus)
        pub.start()
        wait_until(lambda: len(got) >= 20, "publications before the outage", 60)
        router.popen.send_signal(signal.SIGKILL)
        router.popen.wait(10)
        pub.limit = down_at = pub.sent + n_during
        wait_until(lambda: pub.sent >= down_at, "publications during the outage", 60)
        start_router(port)
        pub.limit = None
        wait_until(lambda: got and got[-1] >= down_at, "publications after the outage", 60)
        pub.halt.set()
        pub.join()
        wait_until(lambda: got[-1] == pub.sent - 1 or sub_bus.missed[KEY], "the last publication",
                   timeout=30)
        return got, pub.sent, sub_bus
    finally:
        pub_bus.close()
        sub_bus.close()


def test_an_outage_within_the_cache_loses_nothing(start_router):
    got, sent, sub = outage(start_router, CACHE // 2)
    assert got == list(range(sent)) and not sub.missed


def test_a_longer_outage_is_detected_and_counted(start_router):
    got, sent, sub = outage(start_router, CACHE * 3)
    assert got == sorted(set(got))  # in order, nothing twice
    gaps = [(a, b) for a, b in zip(got, got[1:], strict=False) if b != a + 1]
    assert sub.missed[KEY] >= CACHE and len(got) + sub.missed[KEY] == sent, (
        len(got), sent, dict(sub.missed), gaps)
