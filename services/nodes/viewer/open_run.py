"""``saguri view RUN``: open a run in rerun's viewer, native or in the browser.

A ``.rrd`` opens as it is; a ``.mcap`` run is converted first (the live viewer's views, into a
temporary ``.rrd`` removed when the viewer exits). The viewer is this environment's ``rerun``
binary, with analytics off like every rerun entry point here (``rerun_env``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from services.nodes.viewer.processes import stop_rerun
from services.nodes.viewer.rerun_env import viewer_binary
from shared.config import ConfigError


def viewer_argv(rrd: Path, web: bool = False, port: int = 9876, web_port: int = 9090,
                bind: str = "127.0.0.1") -> list[str]:
    # the native viewer's gRPC server listens too: on ``bind`` only, as the web one
    argv = [str(viewer_binary()), "--bind", bind, "--port", str(port)]
    if web:  # a web viewer over HTTP and a gRPC server holding the recording
        argv += ["--serve-web", "--web-viewer-port", str(web_port)]
    return [*argv, str(rrd)]


def view(path: str | Path, web: bool = False, port: int = 9876, web_port: int = 9090,
         bind: str = "127.0.0.1") -> int:
    """Open ``path`` (.rrd or .mcap) and wait until the viewer exits; its exit code."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    if path.suffix not in (".rrd", ".mcap"):
        raise ConfigError(f"{path}: expected a run file (.mcap) or a rerun recording (.rrd)")
    if not web and no_display():
        raise ConfigError("no display here (neither DISPLAY nor WAYLAND_DISPLAY is set) for "
                          "rerun's native viewer: give --web and open the address it prints")
    if path.suffix == ".rrd":
        return _run(viewer_argv(path, web, port, web_port, bind), web, port, web_port)
    from services.nodes.viewer.convert import to_rrd
    from shared.recording import RunReader

    reader = RunReader(path)
    with tempfile.TemporaryDirectory(prefix="saguri-view-") as tmp:
        rrd = Path(tmp) / f"{path.stem}.rrd"
        to_rrd(reader.records(), rrd, str(reader.meta.get("run_id") or path.stem))
        return _run(viewer_argv(rrd, web, port, web_port, bind), web, port, web_port)


def no_display() -> bool:
    """A Linux host without a display server: rerun's native viewer cannot open a window."""
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                     or os.environ.get("WAYLAND_DISPLAY"))


def _run(argv: list[str], web: bool, port: int, web_port: int) -> int:
    if web:
        from urllib.parse import quote

        url = quote(f"rerun+http://127.0.0.1:{port}/proxy", safe="")
        print(f"saguri view: open http://127.0.0.1:{web_port}/?url={url} (Ctrl-C stops)",
              file=sys.stderr, flush=True)
    def stop(*_):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    # Its own process group: `rerun` may be a launcher script whose viewer is a child of it,
    # and stopping `saguri view` must stop both.
    # rerun's own info lines (telemetry, loading) only when asked for (RUST_LOG)
    env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
    proc = subprocess.Popen(argv, start_new_session=True, env=env)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        stop_rerun(proc)
        return 0  # stopped on request (Ctrl-C, SIGTERM): a normal end
    finally:
        signal.signal(signal.SIGTERM, previous)
