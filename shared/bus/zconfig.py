"""Zenoh session configuration from ``BusConfig``, and each key's QoS from ``keys.KEYS``.

Only overrides are applied on top of zenoh's defaults (or of a JSON5 file, e.g. TLS/ACL):
mode, endpoints, multicast scouting off (always; it is absent on most CI machines and
containers), then the user's ``KEY:VALUE`` inserts.
"""

from __future__ import annotations

import json
import os
import socket

import zenoh

from shared.config import BusConfig, ConfigError
from shared.contract import keys

_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}


def free_loopback_port() -> int:
    """A TCP port free on 127.0.0.1 now (for test and benchmark routers)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def instance_name(bus: BusConfig) -> str:
    name = bus.instance or os.environ.get("SAGURI_INSTANCE") or f"p{os.getpid()}"
    return keys.chunk(name, "instance")


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    if bus.mode not in ("client", "peer", "router"):
        raise ConfigError(f"bus.mode: expected client, peer or router, got {bus.mode!r}")
    if bus.mode == "client" and not bus.connect:
        raise ConfigError("bus.connect: a client needs at least one router endpoint")
    try:
        conf = zenoh.Config.from_file(bus.zenoh_config) if bus.zenoh_config else zenoh.Config()
    except Exception as e:  # zenoh raises its own ZError
        raise ConfigError(f"bus.zenoh_config {bus.zenoh_config}: {e}") from None
    conf.insert_json5("mode", json.dumps(bus.mode))
    if bus.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    if bus.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    elif bus.mode == "client":
        conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    for item in bus.cfg:
        key, sep, value = item.partition(":")
        if not sep:
            raise ConfigError(f"bus.cfg {item!r}: expected KEY:VALUE")
        try:
            conf.insert_json5(key.strip(), value.strip())
        except Exception as e:
            raise ConfigError(f"bus.cfg {item!r}: {e}") from None
    if json.loads(conf.get_json("scouting/multicast/enabled")) is not False:
        raise ConfigError("multicast scouting must stay disabled")
    return conf


def put_options(key: str) -> dict:
    """Keyword arguments for ``declare_publisher`` of a concrete contract key."""
    spec = keys.parse(key).spec
    return {
        "congestion_control": _CONGESTION[spec.congestion],
        "priority": getattr(zenoh.Priority, spec.priority.upper()),
        "express": spec.express,
    }
