"""The run file: an MCAP file (the format behind ROS 2 bags) holding every bus publication.

Layout (readable by any MCAP tool, e.g. ``mcap info RUN.mcap``):
- header profile ``saguri``; chunks of at most ``chunk_bytes`` (default 64 KiB, zstd), each
  with its CRC; a data-section CRC and a summary CRC when the file was finished;
- one channel per bus key: topic = the key, ``message_encoding = "msgpack"`` (the contract's
  wire bytes, unchanged), channel metadata ``kind`` and ``congestion``;
- one schema per message type: name ``saguri.v1.<Type>``, encoding ``jsonschema``, data = the
  JSON Schema of the msgspec struct (arrays are ``{dtype, shape, data}`` maps); a key off the
  contract gets schema id 0 (no schema);
- per message: ``log_time`` = receive time (ns since the epoch, made non-decreasing so file
  order is time order), ``publish_time`` = the header's ``stamp_ns``, ``sequence`` = the
  header's ``seq`` (mod 2**32); undecodable payloads keep ``publish_time = log_time``, seq 0;
- metadata ``saguri.run`` (run id, part, versions, merged config, config file text, seeds,
  model), ``saguri.run_end`` when finished (counts, drops, model ids, seeds, reason) and
  ``saguri.model`` per model seen; each carries ``crc32`` over its other entries because MCAP
  metadata records have no CRC of their own;
- attachments ``model/<model_id>.msgpack``: the ``ModelReply`` the inference service served.
A file larger than ``rotate_bytes`` continues in ``<stem>.1.mcap``, ``<stem>.2.mcap``, ...;
so does a restarted recorder (a new segment of the same run: ``segment`` in ``saguri.run``),
which never truncates a file already there. A reader joins all parts in order.
"""

from __future__ import annotations

import json
import re
import zlib
from functools import cache
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from shared.contract import keys
from shared.contract import messages as m
from shared.contract.limits import check_structure
from shared.errors import SaguriError

PROFILE = "saguri"
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
SCHEMA_PREFIX = "saguri.v1."
META_RUN = "saguri.run"
META_END = "saguri.run_end"
META_MODEL = "saguri.model"
MODEL_MEDIA_TYPE = "application/msgpack"


class RunFileError(SaguriError, ValueError):
    """A file is not a readable Saguri run: not MCAP, another tool's MCAP, or corrupt."""


class EmptyRunFile(RunFileError):
    """A file cut before its MCAP header was complete (its writer was killed at once)."""


_ARRAY_SCHEMA = {
    "type": "object", "title": "Array",
    "description": "C-order little-endian array: raw bytes of `dtype` with `shape`",
    "properties": {"dtype": {"type": "string"},
                   "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
                   "data": {"type": "string", "contentEncoding": "binary"}},
    "required": ["dtype", "shape", "data"],
}


def _schema_hook(tp):
    if tp is np.ndarray:
        return _ARRAY_SCHEMA
    raise NotImplementedError(tp)


@cache
def message_schema(type_name: str) -> bytes:
    """The JSON Schema (bytes) of contract message ``type_name`` (e.g. ``"BeliefMsg"``)."""
    cls = m.MESSAGE_TYPES[type_name]
    return json.dumps(msgspec.json.schema(cls, schema_hook=_schema_hook),
                      sort_keys=True).encode()


def key_message_type(key: str) -> str | None:
    """The message type published on ``key``, or None for a key off the contract."""
    try:
        spec = keys.parse(key).spec
    except keys.KeyExprError:
        return None
    return spec.message if spec.message in m.MESSAGE_TYPES else None


class _Peek(msgspec.Struct):
    header: m.Header


_peek = msgspec.msgpack.Decoder(_Peek)


def peek_header(payload: bytes) -> m.Header | None:
    """The header of a contract message without decoding its body; None if undecodable (any
    bytes: nesting and sizes are checked before msgspec skips over the body)."""
    try:
        check_structure(payload)
        return _peek.decode(payload).header
    except Exception:  # noqa: BLE001 - whatever the bytes, the recorder records and goes on
        return None


def _crc(entries: dict[str, str]) -> str:
    text = json.dumps({k: entries[k] for k in sorted(entries) if k != "crc32"})
    return f"{zlib.crc32(text.encode()):08x}"


def pack_meta(values: dict[str, Any]) -> dict[str, str]:
    """A metadata dict as MCAP wants it (str -> str): non-strings as JSON, plus ``crc32``."""
    out = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)
           for k, v in values.items()}
    out["crc32"] = _crc(out)
    return out


def unpack_meta(name: str, entries: dict[str, str]) -> dict[str, Any]:
    """Check a metadata record's ``crc32`` and parse its JSON values back."""
    if entries.get("crc32") != _crc(entries):
        raise RunFileError(f"metadata record {name!r} is corrupt (crc32 mismatch)")
    out: dict[str, Any] = {}
    for k, v in entries.items():
        if k == "crc32":
            continue
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


_RUN_ID = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def run_id(given: str = "") -> str:
    """The run id: ``given``, else $SAGURI_RUN_ID (so the recorder and the viewer launched
    together name their files alike), else the UTC time and pid (``20250101t120000z_p42``)."""
    import os
    from datetime import UTC, datetime

    rid = given or os.environ.get("SAGURI_RUN_ID", "")
    if not rid:
        rid = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ").lower() + f"_p{os.getpid()}"
    if not _RUN_ID.match(rid):
        raise RunFileError(f"run id {rid!r}: use letters, digits, '_', '-' and '.'")
    return rid


_PART = re.compile(r"^(?P<stem>.+)\.(?P<n>[1-9][0-9]*)$")


def part_path(path: Path, part: int) -> Path:
    path = Path(path)
    return path if part == 0 else path.with_name(f"{path.stem}.{part}{path.suffix}")


def run_parts(path: str | Path) -> list[Path]:
    """The files of a run: ``path`` (part 0) then ``<stem>.1.mcap``, ... while they exist."""
    path = Path(path)
    match = _PART.match(path.stem)
    if match:  # given a later part: start from part 0
        first = path.with_name(match["stem"] + path.suffix)
        if first.exists():
            path = first
    parts = [path]
    while (nxt := part_path(path, len(parts))).exists():
        parts.append(nxt)
    return parts


class _EpisodeSeed(msgspec.Struct):
    header: m.Header
    seed: int = 0


_episode_seed = msgspec.msgpack.Decoder(_EpisodeSeed)


def episode_seed(payload: bytes) -> tuple[int, int] | None:
    """(episode, seed) of an encoded ``EpisodeEvent``; None if it does not decode."""
    try:
        ev = _episode_seed.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError, ValueError, RecursionError):
        return None
    return ev.header.episode, ev.seed
