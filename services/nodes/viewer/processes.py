"""The rerun processes the viewer starts for ``spawn`` and ``serve``, bound to
``viewer.bind`` (loopback by default). rerun's own ``spawn`` and ``serve_web_viewer`` take no
bind address and listen on every interface (0.0.0.0), so the viewer runs this environment's
``rerun`` binary itself with ``--bind``: ``spawn`` a native viewer with its gRPC server,
``serve`` a gRPC server and the web viewer (``--serve-web``). No rerun import here."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import tempfile
import time

from services.nodes.viewer.rerun_env import viewer_binary
from shared.errors import SaguriError


class ViewerProcessError(SaguriError, RuntimeError):
    """The rerun process did not start listening (a port in use, no display, ...)."""


def connect_host(bind: str) -> str:
    """Where a local client reaches a server bound to ``bind``."""
    return "127.0.0.1" if bind in ("0.0.0.0", "", "::") else bind  # noqa: S104


def rerun_argv(mode: str, bind: str, port: int, web_port: int, memory_limit: str,
               server_memory_limit: str, headless: bool = False) -> list[str]:
    argv = [str(viewer_binary()), "--bind", bind, "--port", str(port),
            "--server-memory-limit", server_memory_limit]
    if mode == "serve":
        return [*argv, "--serve-web", "--web-viewer-port", str(web_port)]
    return [*argv, "--memory-limit", memory_limit, *(["--headless"] if headless else [])]


def _accepts(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def start_rerun(argv: list[str], host: str, ports: list[int],
                timeout_s: float = 30.0) -> subprocess.Popen:
    """Start ``argv`` in its own process group (the venv's ``rerun`` is a script whose viewer
    is its child: ``stop_rerun`` ends both) and wait until every port accepts connections."""
    log = tempfile.TemporaryFile()  # noqa: SIM115  (its last words if it fails)
    env = {**os.environ, "RERUN_APP_ONLY": "true"}  # as rerun's spawn: no first-run prompts
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                            env=env, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while not all(_accepts(host, p) for p in ports):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_rerun(proc)
            log.seek(0)
            lines = [x for x in log.read().decode("utf-8", "replace").splitlines() if x.strip()]
            said = lines[-1].strip() if lines else "no output"
            raise ViewerProcessError(
                f"viewer: rerun ({' '.join(argv[1:])}) did not listen on {host}:"
                f"{','.join(map(str, ports))} within {timeout_s:g} s: {said}")
        time.sleep(0.05)
    log.close()
    return proc


def stop_rerun(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """End ``proc`` and its process group (a ``rerun`` launcher script and the viewer it
    started): SIGTERM, then SIGKILL if it has not exited within ``grace_s``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(grace_s)
            return
        except subprocess.TimeoutExpired:
            continue
    proc.poll()
