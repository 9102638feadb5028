"""What a service needs of its process: the versions it reports, its session, its signals."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable


def versions() -> dict[str, str]:
    """The versions every status carries."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist, name in (("saguri", "saguri"), ("eclipse-zenoh", "zenoh")):
        try:
            out[name] = version(dist)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


def open_bus(bus_cfg):
    """A zenoh session from ``BusConfig`` (a context manager)."""
    from shared.bus.zbus import ZenohBus

    return ZenohBus.open(bus_cfg)


def install_signals(stop: Callable[[], None]) -> Callable[[], None]:
    """SIGINT and SIGTERM call ``stop`` (main thread only); returns what restores them."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {s: signal.signal(s, lambda *_: stop()) for s in (signal.SIGINT, signal.SIGTERM)}
    return lambda: [signal.signal(s, h) for s, h in previous.items()]
