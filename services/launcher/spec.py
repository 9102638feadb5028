"""Launch specs (``deploy/*.toml``): which processes to start, in order, and how.

    [launch]
    robot = "sim"                       # passed to every process as --set bus.robot=...
    connect = "tcp/127.0.0.1:7447"      # the router the launcher and the clients connect to
    config = "config/local.toml"        # optional, relative to the spec: --config of processes
    set = ["planner.policy=greedy"]     # optional overrides for every process
    ready_timeout_s = 60                # per process
    grace_s = 5                         # SIGTERM -> SIGKILL
    backoff_s = [0.5, 10.0]             # first and largest restart delay (doubles each time)

    [[process]]
    name = "planner"                    # [planner] log prefix and liveliness instance
    run = "planner"                     # -> saguri run planner <bus flags> <args>
    args = ["--set", "planner.policy=lazy"]
    restart = "on-failure"              # on-failure (default) | always | never

    [[process]]
    name = "router"
    command = ["saguri", "router", "--listen", "tcp/127.0.0.1:7447"]
    service = "router"                  # token alive/<service>/<name> marks it ready
"""

from __future__ import annotations

import math
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

from services.launcher.spec_args import substitute
from shared.config import ConfigError, read_toml
from shared.contract import keys

LAUNCH_KEYS = {"robot", "connect", "config", "set", "ready_timeout_s", "grace_s", "backoff_s",
               "name", "description"}
PROCESS_KEYS = {"name", "run", "command", "service", "args", "restart", "ready", "env",
                "bus_flags"}


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    argv: tuple[str, ...]
    service: str  # liveliness token alive/<service>/<name>
    restart: str = "on-failure"
    ready: str = "token"  # token | none
    env: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class LaunchSpec:
    path: Path
    robot: str
    connect: str
    config: Path | None
    sets: tuple[str, ...]
    ready_timeout_s: float
    grace_s: float
    backoff_s: tuple[float, float]
    processes: tuple[ProcessSpec, ...]


def _chunk(value, what: str) -> str:
    try:
        return keys.chunk(value, what)
    except keys.KeyExprError as e:
        raise ConfigError(str(e)) from None


def _seconds(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and value >= 0):
        raise ConfigError(f"{what} must be a number of seconds >= 0, got {value!r}")
    return float(value)


def _strings(value, what: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise ConfigError(f"{what} must be a list of strings, got {value!r}")
    return value


def _saguri(argv: list[str]) -> list[str]:
    if argv and argv[0] == "saguri":
        return [sys.executable, "-m", "services.cli", *argv[1:]]
    if argv and argv[0] in ("python", "python3"):
        return [sys.executable, *argv[1:]]
    return argv


BUILT_IN = Path(__file__).with_name("specs")  # shipped in the package: local, robot, planner


def find_spec(name: str | Path) -> Path:
    """A spec file as given, else a built-in spec by name (``local``, ``robot``, ``planner``),
    so an installed package needs no checkout."""
    path = Path(name)
    if path.is_file() or path.suffix or path.name != str(name):
        return path  # a file (reading it says if it is missing)
    built_in = BUILT_IN / f"{path.name}.toml"
    if built_in.is_file():
        return built_in
    names = ", ".join(sorted(p.stem for p in BUILT_IN.glob("*.toml")))
    raise ConfigError(f"launch spec {name!r}: no such file, and not a built-in spec ({names})")


def load_spec(path: str | Path, sets: list[str] = (), only: list[str] = (),
              connect: str | None = None, args: dict[str, str] | None = None) -> LaunchSpec:
    """Parse and check a spec; ``sets`` add overrides, ``only`` selects processes by name,
    ``connect`` replaces the spec's router endpoint, ``args`` its launch arguments
    (``spec_args``)."""
    path = find_spec(path)
    where = str(path)
    raw = substitute(read_toml(path), dict(args or {}), where,
                     {"spec_dir": str(path.resolve().parent)})
    unknown = set(raw) - {"launch", "process"}
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {sorted(unknown)} (expected args, launch, "
                          f"process)")
    launch = raw.get("launch", {})
    bad = set(launch) - LAUNCH_KEYS
    if bad:
        raise ConfigError(f"{where}: unknown [launch] key(s) {sorted(bad)}")
    robot = _chunk(launch.get("robot", "robot"), "launch.robot")
    connect = connect or str(launch.get("connect", "tcp/127.0.0.1:7447"))
    config = launch.get("config")
    config = (path.parent / config).resolve() if config else None
    if config is not None and not config.is_file():
        raise ConfigError(f"{where}: launch.config {config} not found")
    all_sets = (*_strings(launch.get("set", []), f"{where}: launch.set"), *sets)
    backoff = launch.get("backoff_s", [0.5, 10.0])
    if not isinstance(backoff, list):
        raise ConfigError(f"{where}: launch.backoff_s must be [first, largest] seconds")
    backoff = tuple(_seconds(x, f"{where}: launch.backoff_s") for x in backoff)
    if len(backoff) != 2 or not 0 < backoff[0] <= backoff[1]:
        raise ConfigError(f"{where}: launch.backoff_s must be [first, largest] seconds")
    procs, names = [], set()
    for i, p in enumerate(raw.get("process", [])):
        at = f"{where}: process #{i + 1}"
        bad = set(p) - PROCESS_KEYS
        if bad:
            raise ConfigError(f"{at}: unknown key(s) {sorted(bad)}")
        name = _chunk(p.get("name", ""), f"{at} name")
        if name in names:
            raise ConfigError(f"{at}: duplicate name {name!r}")
        names.add(name)
        if ("run" in p) == ("command" in p):
            raise ConfigError(f"{at} ({name}): give exactly one of run or command")
        args = p.get("args", [])
        args = shlex.split(args) if isinstance(args, str) else list(args)
        if "run" in p:
            service = _chunk(p["run"], f"{at} run")
            argv = ["saguri", "run", service]
        else:
            cmd = p["command"]
            argv = shlex.split(cmd) if isinstance(cmd, str) else list(cmd)
            service = p.get("service", "")
        ready = p.get("ready", "token" if service else "none")
        if ready not in ("token", "none"):
            raise ConfigError(f"{at} ({name}): ready must be token or none")
        if ready == "token":
            _chunk(service, f"{at} ({name}) service (needed for a readiness token)")
        restart = p.get("restart", "on-failure")
        if restart not in ("on-failure", "always", "never"):
            raise ConfigError(f"{at} ({name}): restart must be on-failure, always or never")
        bus_flags = p.get("bus_flags", argv[:1] == ["saguri"] or "run" in p)
        if bus_flags:
            argv += ["--instance", name, "--set", f"bus.robot={robot}"]
            if service != "router":
                argv += ["--connect", connect]
                if config is not None:
                    argv += ["--config", str(config)]
                for s in all_sets:
                    argv += ["--set", s]
        argv += args
        env = p.get("env", {})
        if not isinstance(env, dict):
            raise ConfigError(f"{at} ({name}): env must be a table, got {env!r}")
        env = {str(k): str(v) for k, v in env.items()}
        procs.append(ProcessSpec(name, tuple(_saguri(argv)), service, restart, ready, env))
    if only:
        missing = set(only) - names
        if missing:
            raise ConfigError(f"{where}: --only names unknown process(es) {sorted(missing)}")
        procs = [p for p in procs if p.name in only]
    if not procs:
        raise ConfigError(f"{where}: no [[process]] to start")
    ready_timeout = _seconds(launch.get("ready_timeout_s", 60), f"{where}: launch.ready_timeout_s")
    grace = _seconds(launch.get("grace_s", 5), f"{where}: launch.grace_s")
    return LaunchSpec(path, robot, connect, config, tuple(all_sets), ready_timeout, grace,
                      backoff, tuple(procs))
