"""Typed configuration: defaults (dataclasses) < TOML file < ``--set section.key=value``.

A service declares its configuration as a dataclass whose fields are sections (dataclasses);
``ServiceConfig`` already has the ``bus`` section. ``load_config`` layers a TOML file and
``--set`` overrides on top of the defaults, checking every key, type, allowed value
(``Literal[...]``) and limit (``Annotated[int, shared.limits.Limit]``): a mistake is a
``ConfigError`` naming the key, raised while the configuration loads. One deployment file
serves several services, each reading its own sections, so a table of another service
(``SECTIONS``) is skipped -- that service checks its keys -- and a table no service reads is a
mistake too.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from shared.errors import SaguriError
from shared.limits import POSITIVE_SECONDS, QUEUE_SIZE, SHARE, Limit

# Every section some service reads (a test keeps it equal to the services' configurations).
SECTIONS = ("bus", "model", "world", "episode", "inference", "planner", "recorder", "viewer")


class ConfigError(SaguriError, ValueError):
    """A configuration key is unknown or its value has the wrong type."""


@dataclass
class BusConfig:
    robot: str = "robot"  # the <robot> chunk of every key
    # client (services) | router (`saguri router`); never peer: a peer listens on every
    # interface, unauthenticated, around the router's TLS and access control.
    mode: Literal["client", "router"] = "client"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=list)
    zenoh_config: str = ""  # optional JSON5 file of zenoh overrides (TLS, ACL, ...)
    cfg: list[str] = field(default_factory=list)  # zenoh "KEY:JSON5VALUE" inserts
    instance: str = ""  # liveliness instance chunk; "" -> $SAGURI_INSTANCE or p<pid>
    query_timeout_s: Annotated[float, POSITIVE_SECONDS] = 5.0  # default timeout of every query
    heartbeat_s: Annotated[float, POSITIVE_SECONDS] = 1.0  # status publication period
    queue_size: Annotated[int, QUEUE_SIZE] = 1024  # bounded inbox (callbacks only enqueue)
    # Remote queries wait apart from the live messages, at most this many and this many
    # seconds of estimated work; beyond, a query is refused "busy" at once.
    query_queue: Annotated[int, QUEUE_SIZE] = 64
    query_backlog_s: Annotated[float, POSITIVE_SECONDS] = 0.5
    # a query estimated to take longer is refused (too_large)
    max_query_s: Annotated[float, POSITIVE_SECONDS] = 0.5
    # While live messages flow, queries may delay them by about this share of their interval.
    query_live_delay: Annotated[float, SHARE] = 0.1
    max_payload_kb: dict[str, int] = field(default_factory=dict)  # key kind -> largest
    # payload accepted, KiB (defaults: the README's key table)
    # A plain (unencrypted, unauthenticated) listener on a non-loopback address -- a zenoh
    # tcp/udp/ws endpoint, the viewer's server -- is refused unless this says so.
    insecure_listen: bool = False


@dataclass
class ServiceConfig:
    bus: BusConfig = field(default_factory=BusConfig)


C = TypeVar("C")


def is_loopback(host: str) -> bool:
    """``host`` (a name or an address, IPv6 possibly in brackets) is this machine's loopback."""
    host = host.strip().removeprefix("[").removesuffix("]").split("%")[0]
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def refuse_plain_listener(bus: BusConfig, key: str, what: str, host: str) -> None:
    """A ConfigError naming ``key`` for a plain listener on a non-loopback ``host``, unless
    ``bus.insecure_listen`` allows it."""
    if not is_loopback(host) and not bus.insecure_listen:
        raise ConfigError(f"{key}: {what} would listen unencrypted and unauthenticated on "
                          f"{host}, reachable from other hosts; use a loopback address, TLS, "
                          "or say so with bus.insecure_listen=true")


def _check_type(path: str, value: Any, tp: Any) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        inner, *extras = typing.get_args(tp)
        value = _check_type(path, value, inner)
        for limit in extras:
            problem = limit.violation(value) if isinstance(limit, Limit) else None
            if problem:
                raise ConfigError(f"{path}: {problem[1]}")
        return value
    if origin is Literal:
        allowed = typing.get_args(tp)
        if isinstance(value, bool) or value not in allowed:
            raise ConfigError(f"{path}: expected one of {', '.join(map(str, allowed))}, "
                              f"got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return _check_type(path, value, option)
            except ConfigError:
                continue
        raise ConfigError(f"{path}: {value!r} is not {tp}")
    if tp is type(None):
        if value is not None:
            raise ConfigError(f"{path}: expected none")
        return None
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        (item,) = typing.get_args(tp)[:1] or (Any,)
        return [_check_type(f"{path}[{i}]", x, item) for i, x in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table, got {value!r}")
        _, vt = typing.get_args(tp) or (str, Any)
        return {str(k): _check_type(f"{path}.{k}", x, vt) for k, x in value.items()}
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp is Path and isinstance(value, str):
        return Path(value)
    if isinstance(tp, type) and not isinstance(value, tp) or (tp is int and
                                                             isinstance(value, bool)):
        raise ConfigError(f"{path}: expected {getattr(tp, '__name__', tp)}, got {value!r}")
    return value


def _apply(obj: Any, table: dict, prefix: str = "") -> None:
    hints = typing.get_type_hints(type(obj), include_extras=True)
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if key not in names:
            sections = () if prefix else SECTIONS
            if key in sections and isinstance(value, dict):
                continue  # another service's table
            known = sorted({*names, *sections})
            raise ConfigError(f"unknown configuration key {path!r} (known: "
                              f"{', '.join(prefix + n for n in known)})")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{path}: is a section, expected a table")
            _apply(current, value, f"{path}.")
        else:
            setattr(obj, key, _check_type(path, value, hints[key]))


def parse_set(item: str) -> dict:
    """``a.b=c`` -> {"a": {"b": c}}; c is a TOML value (``3``, ``true``, ``["x"]``, ``"s"``)
    or, if it is not valid TOML, a bare string."""
    key, sep, raw = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {item!r}: expected section.key=value")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    out: dict = {}
    node = out
    parts = key.strip().split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return out


def read_toml(path: str | Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"configuration file {path}: {e}") from None


def load_config(cls: type[C], path: str | Path | None = None, sets: list[str] = (),
                table: dict | None = None) -> C:
    """Defaults of ``cls`` < TOML ``path`` (or an already parsed ``table``) < ``sets``."""
    cfg = cls()
    if path:
        _apply(cfg, read_toml(path))
    if table:
        _apply(cfg, table)
    for item in sets:
        _apply(cfg, parse_set(item))
    return cfg


def as_dict(cfg: Any) -> dict:
    """The merged configuration as plain data (for run metadata and logs)."""
    return dataclasses.asdict(cfg)
