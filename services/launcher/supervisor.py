"""The launcher: start processes with subprocess, wait for their liveliness tokens, stream
their output with a ``[name]`` prefix, restart crashed ones with exponential backoff, stop
them all (SIGTERM, then SIGKILL after a grace period) in reverse order, the recorder and
viewer after the services they record, the routers last."""

from __future__ import annotations

import os
import queue
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from services.launcher.spec import LaunchSpec, ProcessSpec
from shared.bus.base import QueryError
from shared.bus.zbus import ZenohBus
from shared.config import ServiceConfig, load_config
from shared.contract import keys
from shared.errors import SaguriError
from shared.recording.format import run_id

_print_lock = threading.Lock()
OBSERVERS = ("recorder", "viewer")  # they subscribe to what the others publish: stopped after


def say(name: str, line: str, stream=None) -> None:
    with _print_lock:
        out = stream or sys.stdout
        out.write(f"[{name}] {line}\n")
        out.flush()


def _last_line(path: Path) -> str:
    try:
        lines = [x for x in path.read_text(errors="replace").splitlines() if x.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


class LaunchError(SaguriError, RuntimeError):
    """A process could not be started or did not become ready."""


@dataclass
class Running:
    spec: ProcessSpec
    popen: subprocess.Popen | None = None
    started: float = 0.0
    restarts: int = 0
    next_start: float | None = None  # scheduled restart time
    ready: bool = False
    reader: threading.Thread | None = None
    history: list[int] = field(default_factory=list)  # exit codes
    last_line: str = ""  # of its output: why it exited, when it says so


class Launcher:
    def __init__(self, spec: LaunchSpec, stable_s: float = 10.0, log_dir: Path | None = None,
                 verbose: bool = False, log_file: Path | None = None, echo: bool = True,
                 on_ready: Callable[[str], None] | None = None):
        """``log_dir``: each process's output goes to ``<log_dir>/<name>.log`` instead of
        this process's stdout (prefixed). ``verbose``: print each command line (quoted, so
        it can be pasted into a shell). ``log_file``: every line (the processes' output and
        the launcher's own, prefixed) is also appended there; ``echo=False`` keeps them off
        stdout. ``on_ready(name)``: called as each process becomes ready."""
        self.spec = spec
        self.verbose = verbose
        self.echo = echo
        self.on_ready = on_ready
        self._log = open(log_file, "a", encoding="utf-8") if log_file else None  # noqa: SIM115
        self.stable_s = stable_s  # a process up this long gets its backoff reset
        self.log_dir = log_dir
        self.procs = [Running(p) for p in spec.processes]
        self.bus: ZenohBus | None = None
        self._alive: set[str] = set()
        self._events: queue.Queue = queue.Queue()
        self._watches: list = []
        # The launcher reads only [bus]; other sections' overrides are for the processes.
        bus_sets = [s for s in spec.sets if s.strip().startswith("bus.")]
        cfg = load_config(ServiceConfig, spec.config, bus_sets)
        cfg.bus.robot, cfg.bus.mode, cfg.bus.connect = spec.robot, "client", [spec.connect]
        self.bus_cfg = cfg.bus
        # One run id for the whole launch: the recorder's .mcap and the viewer's .rrd.
        self.run_id = run_id()

    def say(self, name: str, line: str) -> None:
        if self._log is not None:
            with _print_lock:
                if not self._log.closed:
                    self._log.write(f"[{name}] {line}\n")
                    self._log.flush()
        if self.echo:
            say(name, line)

    def _ready(self, r: Running) -> None:
        r.ready = True
        self.say("launch", f"{r.spec.name} ready")
        if self.on_ready is not None:
            self.on_ready(r.spec.name)

    # -- processes -------------------------------------------------------------------------
    def token(self, p: ProcessSpec) -> str:
        return keys.alive(self.spec.robot, p.service, p.name)

    def _spawn(self, r: Running) -> None:
        env = {**os.environ, "SAGURI_INSTANCE": r.spec.name, "PYTHONUNBUFFERED": "1",
               "SAGURI_RUN_ID": self.run_id, **r.spec.env}
        out = subprocess.PIPE
        if self.log_dir is not None:
            out = open(Path(self.log_dir) / f"{r.spec.name}.log", "ab")  # noqa: SIM115
        try:
            # Never fork a process holding a session: subprocess execs at once in the child.
            r.popen = subprocess.Popen(list(r.spec.argv), stdout=out,
                                       stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                       env=env, start_new_session=True)
        except OSError as e:
            raise LaunchError(f"cannot start {r.spec.name}: {e}") from None
        finally:
            if out is not subprocess.PIPE:
                out.close()  # the child holds its own descriptor
        r.started, r.ready, r.next_start = time.monotonic(), False, None
        if out is subprocess.PIPE:
            r.reader = threading.Thread(target=self._pump, args=(r, r.popen), daemon=True)
            r.reader.start()
        self.say("launch", f"started {r.spec.name} (pid {r.popen.pid})"
                 + (f": {shlex.join(r.spec.argv)}" if self.verbose else ""))

    def _pump(self, r: Running, popen: subprocess.Popen) -> None:
        for raw in iter(popen.stdout.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\n")
            if line.strip():
                r.last_line = line
            self.say(r.spec.name, line)
        popen.stdout.close()

    def _on_alive(self, key: str, alive: bool) -> None:
        self._events.put((key, alive))  # zenoh thread: only enqueue

    def _drain_events(self) -> None:
        while True:
            try:
                key, alive = self._events.get_nowait()
            except queue.Empty:
                return
            (self._alive.add if alive else self._alive.discard)(key)
            for r in self.procs:
                if self.token(r.spec) == key:
                    if alive and not r.ready:
                        self._ready(r)
                    elif not alive and r.ready:
                        r.ready = False
                        self.say("launch", f"{r.spec.name} no longer alive")

    def _connect(self, deadline: float, r: Running) -> None:
        while self.bus is None:
            try:
                self.bus = ZenohBus.open(self.bus_cfg)
            except QueryError as e:
                if r.popen and r.popen.poll() is not None:
                    raise self._exited(r) from None
                if time.monotonic() > deadline:
                    raise LaunchError(f"launcher: {e}") from None
                time.sleep(0.1)
        # One watch per expected token (not alive/**): an ACL may grant only these keys.
        self._watches = [self.bus.watch_alive(self.token(r.spec), self._on_alive)
                         for r in self.procs if r.spec.ready == "token"]

    def _wait_ready(self, r: Running, stop: threading.Event) -> None:
        deadline = time.monotonic() + self.spec.ready_timeout_s
        if self.bus is None:
            self._connect(deadline, r)
        if r.spec.ready == "none":
            if self.on_ready is not None:
                self.on_ready(r.spec.name)
            return
        while not r.ready:
            self._drain_events()
            if r.ready or stop.is_set():
                return
            if r.popen.poll() is not None:
                raise self._exited(r)
            if time.monotonic() > deadline:
                raise LaunchError(f"{r.spec.name} not ready (no token {self.token(r.spec)}) "
                                  f"after {self.spec.ready_timeout_s:g} s")
            time.sleep(0.02)

    def _exited(self, r: Running) -> LaunchError:
        if r.reader is not None:
            r.reader.join(2)  # its last words
        elif self.log_dir is not None:
            r.last_line = _last_line(Path(self.log_dir) / f"{r.spec.name}.log")
        said = r.last_line.removeprefix("saguri: error: ")
        return LaunchError(f"{r.spec.name} exited with code {r.popen.returncode} before it was "
                           "ready" + (f" ({said})" if said else ""))

    # -- lifecycle -------------------------------------------------------------------------
    def start(self, stop: threading.Event | None = None) -> None:
        """Check every process's configuration (``preflight``), then start them in order, each
        only once the previous is ready."""
        from services.launcher.preflight import preflight

        stop = stop or threading.Event()
        preflight(self.spec)
        for r in self.procs:
            if stop.is_set():
                return
            self._spawn(r)
            self._wait_ready(r, stop)

    def supervise(self, stop: threading.Event) -> None:
        """Restart crashed processes until ``stop`` is set or every process has ended."""
        first, largest = self.spec.backoff_s
        while not stop.is_set():
            self._drain_events()
            now = time.monotonic()
            for r in self.procs:
                if r.next_start is not None and now >= r.next_start:
                    self._spawn(r)
                    continue
                if r.popen is None or r.next_start is not None or r.popen.poll() is None:
                    continue
                code = r.popen.returncode
                r.history.append(code)
                again = r.spec.restart == "always" or (r.spec.restart == "on-failure"
                                                       and code != 0)
                if not again:
                    self.say("launch", f"{r.spec.name} exited with code {code}")
                    r.popen = None
                    continue
                if now - r.started > self.stable_s:
                    r.restarts = 0
                delay = min(largest, first * 2 ** r.restarts)
                r.restarts += 1
                r.next_start = now + delay
                self.say("launch", f"{r.spec.name} exited with code {code}; restart "
                         f"#{r.restarts} in {delay:g} s")
            if all(r.popen is None and r.next_start is None for r in self.procs):
                self.say("launch", "every process has ended")
                return
            stop.wait(0.05)

    def stop(self) -> None:
        """SIGTERM in reverse order, SIGKILL after the grace period, in three stages, each
        once the previous one has exited: the services that act (sim driver, planner, ...),
        then those that record and view them (``OBSERVERS``), then the routers. A service's
        last publications (a sim driver stopped inside an episode says the episode ended
        ``interrupted``) leave with its session's close, so they reach a recorder that is
        still subscribed; stopped together, the recorder was often gone before them."""
        routers = [r for r in self.procs if r.spec.service == "router"]
        observers = [r for r in reversed(self.procs) if r.spec.service in OBSERVERS]
        others = [r for r in reversed(self.procs) if r not in routers and r not in observers]
        self._terminate(others)
        self._terminate(observers)
        if self.bus is not None:
            self._watches.clear()
            self.bus.close()
            self.bus = None
        self._terminate(list(reversed(routers)))
        if self._log is not None:
            with _print_lock:
                self._log.close()

    def _terminate(self, procs: list[Running]) -> None:
        live = [r for r in procs if r.popen is not None and r.popen.poll() is None]
        for r in live:
            r.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + self.spec.grace_s
        for r in live:
            try:
                r.popen.wait(max(0.0, deadline - time.monotonic()))
                self.say("launch", f"{r.spec.name} stopped (code {r.popen.returncode})")
            except subprocess.TimeoutExpired:
                self.say("launch", f"{r.spec.name} ignored SIGTERM for "
                         f"{self.spec.grace_s:g} s; killing it")
                os.killpg(r.popen.pid, signal.SIGKILL)
                r.popen.wait()
        for r in procs:
            if r.reader is not None:
                r.reader.join(2)
            r.next_start = None

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
