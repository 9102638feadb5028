"""Zenoh session configuration from ``BusConfig``, and each key's QoS from ``keys.KEYS``.

Only overrides are applied on top of zenoh's defaults (or of a JSON5 file, e.g. TLS/ACL):
mode, endpoints, multicast scouting off, then the user's ``KEY:VALUE`` inserts. It fails
closed, naming the key: peer mode (a peer listens on every interface, around the router's TLS
and access control) and multicast scouting are refused from every source (``bus.mode``, the
file, ``bus.cfg``), a file's setting is never silently overridden, and a plain listener (tcp,
udp, ws) on a non-loopback address needs ``bus.insecure_listen = true``.
"""

from __future__ import annotations

import json
import os
import re
import socket

import zenoh

from shared.config import BusConfig, ConfigError, refuse_plain_listener
from shared.contract import keys

_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}
MODES = ("client", "router")
ENCRYPTED = ("tls", "quic")  # listeners that authenticate and encrypt
LOCAL = ("unixsock-stream", "unixpipe", "vsock")  # listeners other hosts cannot reach


def free_loopback_port() -> int:
    """A TCP port free on 127.0.0.1 now (for test and benchmark routers)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def instance_name(bus: BusConfig) -> str:
    name = bus.instance or os.environ.get("SAGURI_INSTANCE") or f"p{os.getpid()}"
    return keys.chunk(name, "instance")


def zenoh_message(error: BaseException | str) -> str:
    """A zenoh error's text without the Rust source locations it appends."""
    return re.sub(r"\s*at /\S+\.rs:\d+\.?", "", str(error)).strip()


def _get(conf: zenoh.Config, key: str):
    return json.loads(conf.get_json(key))


def _file_config(bus: BusConfig) -> zenoh.Config:
    """The ``bus.zenoh_config`` file (or zenoh's defaults), refused if it asks for what the
    bus never does; a key the file leaves unset reads as null."""
    if not bus.zenoh_config:
        return zenoh.Config()
    where = f"bus.zenoh_config {bus.zenoh_config}"
    try:
        conf = zenoh.Config.from_file(bus.zenoh_config)
    except Exception as e:  # zenoh raises its own ZError
        raise ConfigError(f"{where}: {zenoh_message(e)}") from None
    mode = _get(conf, "mode")
    if mode is not None and mode != bus.mode:
        raise ConfigError(f"{where}: sets mode {mode!r}, but this process runs as a "
                          f"{bus.mode} (bus.mode); peer mode is never allowed")
    if _get(conf, "scouting/multicast/enabled") not in (None, False):
        raise ConfigError(f"{where}: enables multicast scouting, which the bus never uses "
                          "(remove scouting/multicast/enabled or set it to false)")
    return conf


def _listeners(conf: zenoh.Config, mode: str) -> list[str]:
    endpoints = _get(conf, "listen/endpoints") or []
    if isinstance(endpoints, dict):
        endpoints = endpoints.get(mode) or []
    return [str(e) for e in endpoints]


def check_listeners(bus: BusConfig, endpoints: list[str], key: str = "bus.listen") -> None:
    """Refuse a plain listener (tcp, udp, ws, ...) on a non-loopback address unless
    ``bus.insecure_listen`` says so; ``key`` names where the endpoints come from."""
    for endpoint in endpoints:
        protocol, _, address = endpoint.partition("/")
        if protocol in ENCRYPTED or protocol in LOCAL:
            continue
        host = address.split("?")[0].split("#")[0].rpartition(":")[0] or address
        refuse_plain_listener(bus, key, f"{endpoint} ({protocol}, no TLS)", host)


ENDPOINT = re.compile(r"[a-z][a-z0-9-]*/[^/\s].*")  # <protocol>/<address>[?...][#...]


def _check_endpoints(key: str, endpoints: list[str]) -> None:
    for e in endpoints:
        if not isinstance(e, str) or not ENDPOINT.fullmatch(e):
            raise ConfigError(f"{key}: {e!r} is not a zenoh endpoint (<protocol>/<address>, "
                              "e.g. tcp/127.0.0.1:7447 or tls/robot-host:7448)")


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    _check_endpoints("bus.connect", bus.connect)
    _check_endpoints("bus.listen", bus.listen)
    if bus.mode not in MODES:
        raise ConfigError(f"bus.mode: expected client or router (never peer: a peer listens "
                          f"on every interface, unauthenticated), got {bus.mode!r}")
    if bus.mode == "client" and not bus.connect:
        raise ConfigError("bus.connect: a client needs at least one router endpoint")
    conf = _file_config(bus)
    file_listens = _get(conf, "listen/endpoints") != _get(zenoh.Config(), "listen/endpoints")
    conf.insert_json5("mode", json.dumps(bus.mode))
    if bus.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    if bus.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    elif bus.mode == "client" and not file_listens:
        conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    if bus.mode == "client":  # back within half a second of a restarted router (zenoh: 4 s)
        conf.insert_json5("connect/retry", RECONNECT)
    for item in bus.cfg:
        key, sep, value = item.partition(":")
        if not sep:
            raise ConfigError(f"bus.cfg {item!r}: expected KEY:VALUE")
        try:
            conf.insert_json5(key.strip(), value.strip())
        except Exception as e:
            raise ConfigError(f"bus.cfg {item!r}: {zenoh_message(e)}") from None
    if _get(conf, "scouting/multicast/enabled") is not False:
        raise ConfigError("bus.cfg: multicast scouting must stay disabled")
    if _get(conf, "mode") != bus.mode:
        raise ConfigError(f"bus.cfg: sets mode {_get(conf, 'mode')!r}; the mode is bus.mode "
                          "(client or router)")
    from_cfg = any(item.strip().startswith("listen") for item in bus.cfg)
    source = ("bus.cfg" if from_cfg else "bus.listen" if bus.listen or not file_listens
              else f"bus.zenoh_config {bus.zenoh_config}")
    check_listeners(bus, _listeners(conf, bus.mode), source)
    return conf


RECONNECT = "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 1.5}"


def put_options(key: str) -> dict:
    """Keyword arguments for ``declare_publisher`` of a concrete contract key."""
    spec = keys.parse(key).spec
    return {
        "congestion_control": _CONGESTION[spec.congestion],
        "priority": getattr(zenoh.Priority, spec.priority.upper()),
        "express": spec.express,
    }
