"""The viewer: the live loop in rerun (the only code that imports rerun, with ``views`` and
``blueprint``). Subscribes to every key of its robot; each valid message goes through
``LoopLogger``. Outputs (``viewer.outputs``, any combination): ``save`` a .rrd (the headless
default), ``spawn`` a native viewer (this environment's ``rerun`` binary), ``connect`` to a
running one, ``serve`` a gRPC server and the web viewer on ``web_port`` (open ``web_url``);
``spawn`` and ``serve`` listen on ``bind`` only (loopback unless configured; ``processes``).
Memory limits apply to the spawned viewer and the server. ``foxglove``: a live Foxglove
WebSocket server on ``bind:foxglove_port`` with the topics of ``saguri export --to foxglove``
(``services.export.live``), beside or instead of rerun."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, get_args

import rerun as rr

from services.nodes.viewer.blueprint import blueprint
from services.nodes.viewer.processes import connect_host, rerun_argv, start_rerun, stop_rerun
from services.nodes.viewer.views import LoopLogger
from shared.agentconfig import AgentConfig
from shared.bus.service import Service
from shared.config import ConfigError, refuse_plain_listener
from shared.contract import codec, keys
from shared.limits import SECONDS
from shared.recording.format import run_id

log = logging.getLogger("saguri.viewer")
Output = Literal["save", "spawn", "connect", "serve", "foxglove"]
RERUN_OUTPUTS = ("save", "spawn", "connect", "serve")
OUTPUTS: tuple[str, ...] = get_args(Output)
APP_ID = "saguri"


@dataclass
class ViewerSection:
    outputs: list[Output] = field(default_factory=lambda: ["save"])
    path: str = ""  # .rrd of "save"; "" -> <dir>/<run_id>.rrd
    dir: str = "runs"
    run_id: str = ""  # rerun recording id; "" -> $SAGURI_RUN_ID, else UTC time and pid
    url: str = "rerun+http://127.0.0.1:9876/proxy"  # "connect" target
    bind: str = "127.0.0.1"  # "serve" and "spawn" listen here: loopback unless changed
    port: int = 9876  # "serve" and "spawn" port
    web_port: int = 9090  # "serve": the web viewer's HTTP port (its assets only; data is gRPC)
    memory_limit: str = "25%"  # the spawned viewer drops its oldest data beyond this
    server_memory_limit: str = "256MiB"  # the gRPC server's buffer for late viewers
    foxglove_port: int = 8765  # "foxglove": the Foxglove WebSocket server's port
    # at most one image per camera entity per this period
    image_period_s: Annotated[float, SECONDS] = 0.5


@dataclass
class ViewerConfig(AgentConfig):
    viewer: ViewerSection = field(default_factory=ViewerSection)


def grpc_url(vc: ViewerSection) -> str:
    return f"rerun+http://{connect_host(vc.bind)}:{vc.port}/proxy"


def web_url(vc: ViewerSection) -> str:
    """The address to open in a browser for the "serve" output."""
    from urllib.parse import quote

    return (f"http://{connect_host(vc.bind)}:{vc.web_port}/"
            f"?url={quote(grpc_url(vc), safe='')}")


def open_recording(vc: ViewerSection, run_id: str,
                   started: list | None = None) -> tuple[rr.RecordingStream, Path | None]:
    """A recording stream with the configured sinks and the blueprint; the .rrd path if saved.
    The rerun server process of ``serve`` is appended to ``started`` (``stop_rerun`` it)."""
    started = [] if started is None else started
    bad = [o for o in vc.outputs if o not in OUTPUTS]
    if bad or not vc.outputs:
        raise ConfigError(f"viewer.outputs: expected some of {', '.join(OUTPUTS)}, got "
                          f"{vc.outputs!r}")
    rec = rr.RecordingStream(APP_ID, recording_id=run_id)
    sinks, path = [], None
    for out in vc.outputs:
        if out == "save":
            path = Path(vc.path) if vc.path else Path(vc.dir) / f"{run_id}.rrd"
            path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(path)))
        elif out == "connect":
            sinks.append(rr.GrpcSink(vc.url))
        elif out in ("serve", "spawn"):  # a rerun process of ours, on viewer.bind only
            argv = rerun_argv(out, vc.bind, vc.port, vc.web_port, vc.memory_limit,
                              vc.server_memory_limit)
            ports = [vc.port, vc.web_port] if out == "serve" else [vc.port]
            proc = start_rerun(argv, connect_host(vc.bind), ports)
            if out == "serve":
                started.append(proc)  # a spawned native viewer outlives the service
            sinks.append(rr.GrpcSink(grpc_url(vc)))
    rec.set_sinks(*sinks, default_blueprint=blueprint())
    return rec, path


def _run_id(vc: ViewerSection) -> str:
    try:
        return run_id(vc.run_id)
    except ValueError as e:
        raise ConfigError(f"viewer.run_id: {e}") from None


def close_recording(rec: rr.RecordingStream) -> None:
    rec.flush(timeout_sec=10.0)
    rec.disconnect()


class ViewerService(Service):
    """Viewer: the live loop in rerun (images, sounds, bags, posterior, IG, decisions)."""

    name = "viewer"
    config_class = ViewerConfig

    @classmethod
    def check_config(cls, cfg: ViewerConfig) -> None:
        vc = cfg.viewer
        if not vc.outputs:
            raise ConfigError(f"viewer.outputs: expected some of {', '.join(OUTPUTS)}, got []")
        for out, what in (("serve", "the viewer's gRPC server and web viewer"),
                          ("spawn", "the spawned viewer's gRPC server"),
                          ("foxglove", "the Foxglove WebSocket server")):
            if out in vc.outputs:
                refuse_plain_listener(cfg.bus, "viewer.bind", what, vc.bind)
        _run_id(vc)

    def setup(self) -> None:
        vc = self.cfg.viewer
        rid = _run_id(vc)
        self.servers: list = []
        self.rec = self.path = self.logger = self.foxglove = None
        if "foxglove" in vc.outputs:
            from services.export.live import FoxgloveLive

            self.foxglove = FoxgloveLive(vc.bind, vc.foxglove_port)
        if any(o in RERUN_OUTPUTS for o in vc.outputs):
            self.rec, self.path = open_recording(vc, rid, self.servers)
            self.logger = LoopLogger(self.rec, vc.image_period_s)
        self.subscribe(keys.robot_all(self.robot), codec.ANY_MESSAGE, self.on_message)
        where = {"save": f"save {self.path}", "serve": f"serve {web_url(vc)}",
                 "foxglove": f"foxglove {self.foxglove.url if self.foxglove else ''}"}
        log.info("viewing robot %s -> %s", self.robot, ", ".join(where.get(o, o)
                                                                 for o in vc.outputs))

    def on_message(self, msg, key: str) -> None:
        now = time.time_ns()
        if self.logger is not None:
            self.logger.log(msg, now)
        if self.foxglove is not None:
            self.foxglove.log(key, msg, now)
        self.counters["logged"] += 1

    def teardown(self) -> None:
        rec = getattr(self, "rec", None)
        if rec is not None:
            close_recording(rec)
            self.rec = None
        for proc in getattr(self, "servers", []):
            stop_rerun(proc)
        self.servers = []
        if getattr(self, "foxglove", None) is not None:
            self.foxglove.stop()
            self.foxglove = None
