"""Bus fixtures: a real zenoh router on loopback (``saguri router`` as a subprocess).

- ``router``: session-scoped endpoint string, e.g. ``"tcp/127.0.0.1:40123"``;
- ``start_router``: factory for a private router (tests that kill or restart it);
- ``bus_config(endpoint, robot)``: a client ``BusConfig`` for in-test sessions;
- ``start_process(argv)``: a subprocess whose output is captured to a file, killed at teardown;
- ``wait_until(condition, what)``: wait for a condition, never for a fixed time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.bus.zconfig import free_loopback_port
from shared.config import BusConfig

REPO = Path(__file__).resolve().parents[1]
ROBOT = "test_bot"


free_port = free_loopback_port


def wait_until(condition, what: str, timeout: float = 15.0, every=None) -> None:
    """Poll ``condition()`` until true (calling ``every()`` between tries, e.g. to publish a
    probe); fail naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        if every is not None:
            every()
        time.sleep(0.02)


def on_disk(path) -> list:
    """The records a recorder has put in its run file so far (none if it cannot be read yet)."""
    from shared.recording import read_run
    from shared.recording.format import RunFileError

    try:
        return read_run(path)[0]
    except (RunFileError, OSError):
        return []


def bus_config(endpoint: str, robot: str = ROBOT, **kw) -> BusConfig:
    return BusConfig(robot=robot, connect=[endpoint], **kw)


def saguri_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def run_service(start_process, endpoint: str, name: str, robot: str, sets, *extra: str):
    """``saguri run NAME`` connected to ``endpoint`` for ``robot`` (instance ``NAME_t``,
    heartbeats every 0.3 s), with ``--set`` for each of ``sets`` and then ``extra``."""
    args = ["run", name, "--connect", endpoint, "--set", f"bus.robot={robot}",
            "--set", "bus.heartbeat_s=0.3", "--instance", f"{name}_t"]
    for s in sets:
        args += ["--set", s]
    return start_process(saguri_argv(*args, *extra), name)


class Proc:
    """A started subprocess with its combined output in ``log`` (a file)."""

    def __init__(self, argv: list[str], log: Path, env: dict | None = None):
        self.argv, self.log_path = argv, log
        self._fh = open(log, "wb")
        self.popen = subprocess.Popen(argv, cwd=REPO, stdout=self._fh, stderr=subprocess.STDOUT,
                                      env={**os.environ, **(env or {})},
                                      start_new_session=True)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_for_output(self, text: str, timeout: float = 15.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.popen.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"{text!r} not seen from {self.argv}:\n{self.output()[-3000:]}")

    def stop(self, timeout: float = 10.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        self._fh.close()
        return self.popen.returncode


@pytest.fixture
def start_process(tmp_path):
    procs: list[Proc] = []

    def start(argv: list[str], name: str = "proc", env: dict | None = None) -> Proc:
        p = Proc(argv, tmp_path / f"{name}-{len(procs)}.log", env)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop()


def _start_router(log_dir: Path, port: int | None = None) -> tuple[str, Proc]:
    endpoint = f"tcp/127.0.0.1:{port or free_port()}"
    proc = Proc(saguri_argv("router", "--listen", endpoint, "--set", f"bus.robot={ROBOT}",
                            "--instance", "test_router"), log_dir / f"router-{os.getpid()}.log")
    proc.wait_for_output("ready")
    return endpoint, proc


@pytest.fixture(scope="session")
def router(tmp_path_factory):
    endpoint, proc = _start_router(tmp_path_factory.mktemp("router"))
    yield endpoint
    proc.stop()


@pytest.fixture
def start_router(tmp_path):
    procs: list[Proc] = []

    def start(port: int | None = None) -> tuple[str, Proc]:
        endpoint, proc = _start_router(tmp_path, port)
        procs.append(proc)
        return endpoint, proc

    yield start
    for p in procs:
        p.stop()
