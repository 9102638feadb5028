"""``RunWriter``: bus publications -> run file(s) (format: ``shared.recording.format``)."""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any, Literal

from mcap.writer import CompressionType, Writer

from shared.contract import keys
from shared.recording import format as f
from shared.recording.format import RunFileError
from shared.recording.reader import RunFile

Compression = Literal["zstd", "lz4", "none"]
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
               "none": CompressionType.NONE}  # keys: the values of Compression


class _DurableFile:
    """An unbuffered output file for the MCAP writer: each record it writes (a closed chunk,
    its indexes, an attachment) goes to the OS at once, so a killed process loses only the
    chunk still being built. (The MCAP writer wraps a raw file in a buffer; this it keeps.)"""

    def __init__(self, path: Path):
        self._raw = open(path, "xb", buffering=0)  # exclusive: never truncate a file
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = self._raw.write(view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    @property
    def closed(self) -> bool:
        return self._raw.closed

    def close(self) -> None:
        self._raw.close()


def existing_run_id(path: Path) -> str | None:
    """The run id of the run already at ``path`` (None: no run there, or none readable)."""
    if not path.exists():
        return None
    for p in f.run_parts(path):
        try:
            rid = RunFile(p, verify=False).meta.get("run_id")
        except f.EmptyRunFile:
            continue
        if rid:
            return str(rid)
    return None


def next_segment(path: Path, run_id: str | None) -> tuple[int, int]:
    """(segment, first part) for a writer starting on ``path``: (0, 0) for a new run, else
    one past the segments and parts already there. Refuses (``RunFileError``) to continue
    another run (its run id differs) or a file that is not a Saguri run."""
    if not path.exists():
        return 0, 0
    parts = f.run_parts(path)
    segment = -1
    for p in parts:
        try:
            meta = RunFile(p, verify=False).meta
        except f.EmptyRunFile:  # a writer killed before its header was out: nothing lost
            continue
        other = meta.get("run_id")
        if run_id and other and other != run_id:
            raise f.RunFileError(f"{p} holds run {other!r}, not {run_id!r}: refusing to add "
                                 f"to it (choose another path or run id)")
        segment = max(segment, int(meta.get("segment", 0)))
    return segment + 1, len(parts)


class RunWriter:
    """Writes one run. ``write(key, payload, log_time_ns)`` appends one publication; chunks
    close at ``chunk_bytes`` or when ``maybe_flush`` finds the open chunk older than
    ``flush_s``, so a killed writer loses at most that much. Past ``rotate_bytes`` (0: never)
    the run continues in the next part file. ``close(end)`` finishes the file (summary,
    CRCs, end metadata).

    An existing file is never overwritten: when the run already has files (a restarted
    recorder), writing continues in the next free part as a new segment of the same run
    (``segment`` in the run metadata counts the writers that wrote the run). A file of
    another run or tool at ``path`` is refused (``RunFileError``)."""

    def __init__(self, path: str | Path, meta: dict[str, Any] | None = None,
                 chunk_bytes: int = 64 * 1024, compression: str = "zstd",
                 rotate_bytes: int = 0, flush_s: float = 0.2):
        if compression not in COMPRESSION:
            raise RunFileError(f"compression must be one of {', '.join(COMPRESSION)}, "
                               f"got {compression!r}")
        if chunk_bytes < 1024 or rotate_bytes < 0 or flush_s <= 0:
            raise RunFileError("chunk_bytes must be >= 1024, rotate_bytes >= 0, flush_s > 0")
        self.path = Path(path)
        self.meta = dict(meta or {})
        self.chunk_bytes, self.compression = chunk_bytes, compression
        self.rotate_bytes, self.flush_s = rotate_bytes, flush_s
        self.counts: Counter[str] = Counter()  # messages per key, all parts
        self.bytes_in = 0  # payload bytes written
        self.undecodable = 0
        self.clock_steps = 0  # receive times clamped to keep the file in time order
        self.paths: list[Path] = []
        self.models: dict[str, dict] = {}
        self._last_log = 0
        self.segment, self._part = next_segment(self.path, self.meta.get("run_id"))
        self.meta["segment"] = self.segment
        self._open_part()

    # -- parts -------------------------------------------------------------------------------
    def _open_part(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:  # exclusive create: never truncate a file that is already there
            path = f.part_path(self.path, self._part)
            try:
                self._fh = _DurableFile(path)
                break
            except FileExistsError:
                self._part += 1
        part = self._part
        self._part += 1
        self._mcap = Writer(self._fh, chunk_size=self.chunk_bytes,
                            compression=COMPRESSION[self.compression], enable_crcs=True,
                            enable_data_crcs=True)
        self._mcap.start(profile=f.PROFILE, library="saguri")
        self._mcap.add_metadata(f.META_RUN, f.pack_meta({**self.meta, "part": part}))
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._part_counts: Counter[str] = Counter()
        self._pending = 0
        self._chunk_t0 = 0.0
        self.paths.append(path)

    def _finish_part(self, end: dict[str, Any]) -> None:
        self._mcap.add_metadata(f.META_END, f.pack_meta({
            **end, "part": self._part - 1, "segment": self.segment,
            "part_counts": dict(self._part_counts),
            "counts": dict(self.counts), "undecodable": self.undecodable,
            "clock_steps": self.clock_steps, "models": sorted(self.models),
            "finished_ns": time.time_ns()}))
        self._mcap.finish()
        self._fh.close()

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is None:
            type_name = f.key_message_type(key)
            sid = 0
            if type_name is not None:
                sid = self._schemas.get(type_name)
                if sid is None:
                    sid = self._schemas[type_name] = self._mcap.register_schema(
                        f.SCHEMA_PREFIX + type_name, f.SCHEMA_ENCODING,
                        f.message_schema(type_name))
            meta = {"message": type_name or ""}
            if type_name is not None:
                spec = keys.parse(key).spec
                meta |= {"kind": spec.kind, "congestion": spec.congestion}
            cid = self._channels[key] = self._mcap.register_channel(
                key, f.MESSAGE_ENCODING, sid, meta)
        return cid

    # -- writing -----------------------------------------------------------------------------
    def write(self, key: str, payload: bytes, log_time_ns: int | None = None,
              publish_time_ns: int | None = None, sequence: int | None = None) -> None:
        """Append one publication; publish time and sequence default to its header's."""
        t = time.time_ns() if log_time_ns is None else int(log_time_ns)
        if t < self._last_log:
            self.clock_steps += 1
            t = self._last_log
        self._last_log = t
        hdr = f.peek_header(payload)
        if hdr is None:
            self.undecodable += 1
        publish, seq = (t, 0) if hdr is None else (hdr.stamp_ns, hdr.seq % 2**32)
        if publish_time_ns is not None:
            publish = int(publish_time_ns)
        if sequence is not None:
            seq = int(sequence)
        if self.rotate_bytes and self._fh.tell() >= self.rotate_bytes:
            self._finish_part({"reason": "rotated"})
            self._open_part()
        self._mcap.add_message(self._channel(key), t, payload, publish, seq)
        self.counts[key] += 1
        self._part_counts[key] += 1
        self.bytes_in += len(payload)
        if self._pending == 0:
            self._chunk_t0 = time.monotonic()
        self._pending += 1

    def add_model(self, model_id: str, payload: bytes, info: dict[str, Any]) -> None:
        """Attach a model (an encoded ``ModelReply``) and its ``saguri.model`` metadata."""
        if model_id in self.models:
            return
        self.models[model_id] = dict(info)
        now = time.time_ns()
        self._mcap.add_attachment(now, now, f"model/{model_id}.msgpack", f.MODEL_MEDIA_TYPE,
                                  payload)
        self._mcap.add_metadata(f.META_MODEL, f.pack_meta({"model_id": model_id, **info}))

    def add_metadata(self, name: str, values: dict[str, Any]) -> None:
        self._mcap.add_metadata(name, f.pack_meta(values))

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a killed process)."""
        self._mcap.flush()
        self._pending = 0

    def maybe_flush(self) -> bool:
        if self._pending and time.monotonic() - self._chunk_t0 >= self.flush_s:
            self.flush()
            return True
        return False

    def close(self, end: dict[str, Any] | None = None) -> list[Path]:
        if not self._fh.closed:
            self._finish_part({"reason": "finished", **(end or {})})
        return self.paths

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close({"reason": "error"} if exc[0] else None)
