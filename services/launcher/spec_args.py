"""Launch arguments, as in ROS 2 launch files: a spec declares them with defaults in ``[args]``,
any string of the spec uses them as ``$(var NAME)``, and ``saguri launch SPEC NAME:=VALUE``
overrides them, e.g. one ``port`` for the router's listener and every client's endpoint:

    [args]
    port = 7447
    robot = "sim"

    [launch]
    robot = "$(var robot)"
    connect = "tcp/127.0.0.1:$(var port)"

``$(var spec_dir)`` is the directory of the spec itself (its symlinks resolved), for files
shipped beside it (``$(var spec_dir)/zenoh/router-tls.json5``).
"""

from __future__ import annotations

import re

from shared.config import ConfigError

_VAR = re.compile(r"\$\(var ([^)]*)\)")
_NAME = re.compile(r"^[a-z_][a-z0-9_]*$")


def parse_assignments(items) -> dict[str, str]:
    """``["port:=7450", "robot:=arm1"]`` -> {"port": "7450", "robot": "arm1"}."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not _NAME.match(name):
            raise ConfigError(f"launch argument {item!r}: expected NAME:=VALUE (e.g. "
                              f"port:=7450)")
        if name in out:
            raise ConfigError(f"launch argument {name!r} given twice")
        out[name] = value
    return out


BUILTIN = ("spec_dir",)


def substitute(raw: dict, given: dict[str, str], where: str,
               builtins: dict[str, str] | None = None) -> dict:
    """``raw`` (a parsed spec) without its ``[args]`` table, every ``$(var NAME)`` replaced by
    the given value or the declared default; an argument the spec does not declare, or a
    ``$(var NAME)`` it does not declare, is a ``ConfigError`` naming it."""
    declared = raw.get("args", {})
    if not isinstance(declared, dict):
        raise ConfigError(f"{where}: [args] must be a table of NAME = default")
    for name, value in declared.items():
        if not _NAME.match(name) or isinstance(value, dict | list):
            raise ConfigError(f"{where}: args.{name}: a launch argument is a lowercase name "
                              f"with a string, number or boolean default")
    reserved = sorted((set(declared) | set(given)) & set(BUILTIN))
    if reserved:
        raise ConfigError(f"{where}: launch argument(s) {', '.join(reserved)} are set by the "
                          f"launcher, not by the spec or the command line")
    unknown = sorted(set(given) - set(declared))
    if unknown:
        raise ConfigError(f"{where}: unknown launch argument(s) {', '.join(unknown)} (this "
                          f"spec takes: {', '.join(sorted(declared)) or 'none'})")
    values = {k: str(v).lower() if isinstance(v, bool) else str(v)
              for k, v in declared.items()} | dict(given) | dict(builtins or {})

    def fill(node, at: str):
        if isinstance(node, str):
            def one(m):
                if m.group(1) not in values:
                    raise ConfigError(f"{where}: {at} uses $(var {m.group(1)}), which [args] "
                                      f"does not declare")
                return values[m.group(1)]
            return _VAR.sub(one, node)
        if isinstance(node, dict):
            return {k: fill(v, f"{at}.{k}" if at else k) for k, v in node.items()}
        if isinstance(node, list):
            return [fill(v, f"{at}[{i}]") for i, v in enumerate(node)]
        return node

    return fill({k: v for k, v in raw.items() if k != "args"}, "")
