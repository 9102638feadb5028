"""Typed configuration: defaults (dataclasses) < TOML file < ``--set section.key=value``.

A service declares its configuration as a dataclass whose fields are sections (dataclasses);
``ServiceConfig`` already has the ``bus`` section. ``load_config`` layers a TOML file and
``--set`` overrides on top of the defaults, checking every key and type: an unknown key or a
value of the wrong type is a ``ConfigError`` naming it. Unknown *tables* of a TOML file are
allowed (one deployment file serves several services, each reading its own sections).
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar


class ConfigError(ValueError):
    """A configuration key is unknown or its value has the wrong type."""


@dataclass
class BusConfig:
    robot: str = "robot"  # the <robot> chunk of every key
    mode: str = "client"  # client (services) | router (`saguri router`) | peer
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=list)
    zenoh_config: str = ""  # optional JSON5 file of zenoh overrides (TLS, ACL, ...)
    cfg: list[str] = field(default_factory=list)  # zenoh "KEY:JSON5VALUE" inserts
    instance: str = ""  # liveliness instance chunk; "" -> $SAGURI_INSTANCE or p<pid>
    query_timeout_s: float = 5.0  # default timeout of every query
    heartbeat_s: float = 1.0  # status publication period
    queue_size: int = 1024  # bounded inbox of a service (callbacks only enqueue)
    max_payload_kb: dict[str, int] = field(default_factory=dict)  # key kind -> largest
    # payload accepted, KiB (defaults: the README's key table)


@dataclass
class ServiceConfig:
    bus: BusConfig = field(default_factory=BusConfig)


C = TypeVar("C")


def _check_type(path: str, value: Any, tp: Any) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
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


def _apply(obj: Any, table: dict, prefix: str, ignore_unknown_tables: bool) -> None:
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if key not in names:
            if ignore_unknown_tables and not prefix and isinstance(value, dict):
                continue
            raise ConfigError(f"unknown configuration key {path!r} (known: "
                              f"{', '.join(sorted(prefix + n for n in names))})")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{path}: is a section, expected a table")
            _apply(current, value, f"{path}.", False)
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
        _apply(cfg, read_toml(path), "", True)
    if table:
        _apply(cfg, table, "", True)
    for item in sets:
        _apply(cfg, parse_set(item), "", False)
    return cfg


def as_dict(cfg: Any) -> dict:
    """The merged configuration as plain data (for run metadata and logs)."""
    return dataclasses.asdict(cfg)
