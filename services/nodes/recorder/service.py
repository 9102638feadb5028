"""The recorder: every publication under ``saguri/@v1/**`` -> one run file (MCAP).

Every publication is written, undecoded, with its receive time, in receive-time order, on the
bus's delivery thread as it arrives (``subscribe_raw(inline=True)``): nothing waits in a queue
between the bus and the writer, so a killed recorder loses only the open chunk (at most
``chunk_kb``, closed once older than ``flush_s``). The loop closes an idle open chunk on time
and fetches models; one lock orders its writes with the delivery thread's. The run file's
metadata holds the versions, the merged configuration (and the TOML file's text), the base seed
and model file hash; the end record adds the seeds and model ids seen. Each model id seen on the
bus is fetched once from inference (``ModelQuery``) and attached. SIGTERM/SIGINT: the file is
finished.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import msgspec

from services.nodes.recorder.throttle import StatusThrottle
from shared.agentconfig import AgentConfig
from shared.bus.base import QueryError
from shared.bus.service import Service, versions
from shared.config import ConfigError, as_dict
from shared.contract import ContractError, decode, encode, keys
from shared.contract import messages as m
from shared.contract.limits import check_structure
from shared.limits import COUNT, POSITIVE_SECONDS, QUEUE_SIZE, SECONDS, Limit
from shared.recording import RunFileError, RunWriter
from shared.recording.format import run_id
from shared.recording.writer import Compression, existing_run_id

log = logging.getLogger("saguri.recorder")


@dataclass
class RecorderSection:
    path: str = ""  # run file; "" -> <dir>/<run_id>.mcap
    dir: str = "runs"
    run_id: str = ""  # "" -> $SAGURI_RUN_ID, else UTC time and pid (20250101t120000z_p42)
    keys: list[str] = field(default_factory=lambda: [keys.ALL])  # what to record
    # chunk size: a killed recorder loses at most the open chunk
    chunk_kb: Annotated[int, Limit(1, None)] = 64
    flush_s: Annotated[float, POSITIVE_SECONDS] = 0.2  # ... closed after this long
    rotate_mb: Annotated[int, COUNT] = 1024  # continue in <stem>.1.mcap past this (0: never)
    compression: Compression = "zstd"
    queue_size: Annotated[int, QUEUE_SIZE] = 65536  # the loop's inbox (publications skip it)
    fetch_models: bool = True  # attach each model seen (asked of inference)
    # heartbeats kept per service instance (0: all), see throttle
    status_period_s: Annotated[float, SECONDS] = 10.0


@dataclass
class RecorderConfig(AgentConfig):
    recorder: RecorderSection = field(default_factory=RecorderSection)


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = dict(versions())
    for dist in ("mcap", "msgspec", "numpy"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "unknown"
    out["python"] = platform.python_version()
    return out


_MODEL_KINDS = {"status", "belief", "decision"}


class _ModelRef(msgspec.Struct):
    model_id: str | None = ""


_model_ref = msgspec.msgpack.Decoder(_ModelRef)


def _model_id(payload: bytes) -> str:
    """The ``model_id`` of a status, belief or decision without decoding the rest ("" if it
    has none or does not decode): the full, checked decode is for model ids not seen yet."""
    try:
        check_structure(payload)
        return _model_ref.decode(payload).model_id or ""
    except Exception:  # noqa: BLE001 - any bytes: the message is recorded all the same
        return ""

MAX_MODELS = 16  # model ids fetched and attached per run (each costs queries to inference)
MAX_SEEDS = 100_000  # episode seeds kept for the end record


class Recorder(Service):
    """Recorder: every bus publication -> one MCAP run file."""

    name = "recorder"
    config_class = RecorderConfig
    tick_s = 0.05

    def __init__(self, cfg: RecorderConfig, bus=None, config_file: str = "",
                 sets: list[str] = ()):
        rc = cfg.recorder  # its values are checked when the configuration loads
        super().__init__(cfg, bus, inbox_size=rc.queue_size)
        try:
            self.run_id = run_id(rc.run_id)
        except ValueError as e:
            raise ConfigError(f"recorder.run_id: {e}") from None
        self.path = Path(rc.path) if rc.path else Path(rc.dir) / f"{self.run_id}.mcap"
        if rc.path and not (rc.run_id or os.environ.get("SAGURI_RUN_ID")):
            try:  # a restarted recorder on a fixed path continues that run, not a new one
                self.run_id = existing_run_id(self.path) or self.run_id
            except RunFileError as e:
                raise ConfigError(f"recorder.path: {e}") from None
        self.config_file, self.sets = config_file, list(sets)
        self.throttle = StatusThrottle(rc.status_period_s)
        self.writer: RunWriter | None = None
        self._writing = threading.Lock()  # the writer: delivery thread(s) and the loop
        self._models: dict[str, dict] = {}  # model id -> {"robot", "tries", "next"}
        self.seeds: dict[str, int] = {}

    @classmethod
    def from_args(cls, cfg, args):
        return cls(cfg, config_file=getattr(args, "config", None) or "",
                   sets=getattr(args, "sets", []))

    def run_metadata(self) -> dict:
        meta = {"run_id": self.run_id, "started_ns": time.time_ns(), "robot": self.robot,
                "host": socket.gethostname(), "recorder": self.source,
                "versions": run_versions(), "config": as_dict(self.cfg), "sets": self.sets,
                "seed": self.cfg.episode.seed, "keys": self.cfg.recorder.keys}
        if self.config_file:
            meta["config_file"] = self.config_file
            try:
                meta["config_text"] = Path(self.config_file).read_text()
            except OSError as e:
                meta["config_text"] = f"(unreadable: {e})"
        try:
            params = self.cfg.model.params_path()
        except ConfigError:
            params = None
        if params is not None and params.is_file():
            meta["model_file"] = str(params)
            meta["model_sha256"] = _file_sha256(params)
            try:
                from shared.model.params import ModelParams

                meta["model_id"] = ModelParams.load(params).model_id
            except Exception as e:  # the file is recorded by hash even if it does not load
                meta["model_id"] = f"(unreadable: {type(e).__name__})"
        return meta

    def setup(self) -> None:
        rc = self.cfg.recorder
        self.writer = RunWriter(self.path, self.run_metadata(), chunk_bytes=rc.chunk_kb * 1024,
                                compression=rc.compression, rotate_bytes=rc.rotate_mb * 2**20,
                                flush_s=rc.flush_s)
        for expr in rc.keys:
            self.subscribe_raw(expr, self._record, inline=True)
        if self.writer.segment:
            log.warning("run %s already has files: continuing as segment %d in %s (nothing "
                        "overwritten)", self.run_id, self.writer.segment, self.writer.paths[0])
        log.info("recording %s to %s", ", ".join(rc.keys), self.writer.paths[0])

    def _record(self, key: str, payload: bytes, t_ns: int) -> None:
        """One publication, on the delivery thread: written at once (the open chunk closed
        when full or older than ``flush_s``), then noted for the end record and models."""
        with self._writing:
            if self.writer is None:  # delivered while the file is being finished
                self.counters["not_recorded_closing"] += 1
                return
            if not self.throttle.keep(key, payload, t_ns):
                self.counters["heartbeats_skipped"] += 1
                return
            self.writer.write(key, payload, t_ns)
            self.writer.maybe_flush()
        self._note(key, payload)  # (calls of _record never overlap: subscribe_raw)

    def _note(self, key: str, payload: bytes) -> None:
        self.counters["recorded"] += 1
        self.counters["recorded_bytes"] += len(payload)
        try:
            parsed = keys.parse(key)
        except keys.KeyExprError:
            return
        if parsed.kind == "episode":
            try:
                ev = decode(payload, m.EpisodeEvent)
            except ContractError:
                return
            if len(self.seeds) < MAX_SEEDS:
                self.seeds[str(ev.header.episode)] = ev.seed
        elif parsed.kind in _MODEL_KINDS and self.cfg.recorder.fetch_models:
            seen = _model_id(payload)
            if not seen or seen in self._models:  # the common case: no full decode
                return
            try:
                mid = decode(payload, m.MESSAGE_TYPES[parsed.spec.message]).model_id
            except ContractError:
                return
            if mid and mid not in self._models:
                if len(self._models) >= MAX_MODELS:
                    self.counters["models_not_fetched"] += 1
                    return
                self._models[mid] = {"robot": parsed.robot, "tries": 0, "next": 0.0}

    def tick(self) -> None:
        with self._writing:  # no publication arriving: the open chunk still closes on time
            self.writer.maybe_flush()
            models = list(self._models.items())
        now = time.monotonic()
        for mid, st in models:
            if st.get("done") or st["tries"] >= 20 or now < st["next"]:
                continue
            self._fetch_model(mid, st)
            break  # at most one query per tick

    def _fetch_model(self, mid: str, st: dict) -> None:
        st["tries"] += 1
        st["next"] = time.monotonic() + 0.5  # inference may not serve models yet
        try:
            reply = self.request(keys.model(st["robot"]), m.ModelQuery(
                header=self.header(), model_id=mid), m.ModelReply, timeout=2.0)
        except QueryError as e:
            self.counters["model_fetch_failed"] += 1
            (log.info if st["tries"] in (1, 20) else log.debug)(
                "model %s not attached (try %d): %s", mid, st["tries"], e)
            return
        h = hashlib.sha256()
        for a in (*reply.phi, reply.beta, reply.weights, reply.n_features):
            h.update(a.tobytes())
        h.update(json.dumps(reply.lam).encode())
        payload = encode(reply)
        with self._writing:
            self.writer.add_model(mid, payload, {
                "sha256": h.hexdigest(), "modalities": list(reply.modalities),
                "n_categories": int(reply.beta.shape[0]) - 1, "lam": reply.lam,
                "action_modality": dict(reply.action_modality)})
        st["done"] = True
        self.counters["models_attached"] += 1

    def teardown(self) -> None:
        if self.writer is None:
            return
        self.drain()  # subscriptions are gone: what the loop still holds (no publications)
        with self._writing:
            writer, self.writer = self.writer, None
            paths = writer.close({"seeds": dict(self.seeds),
                                  "dropped": self.counters["inbox_overflow"],
                                  "recorder_counters": dict(self.counters)})
        log.info("run %s finished: %d messages in %s", self.run_id, self.counters["recorded"],
                 ", ".join(map(str, paths)))
