"""``RunReader``: a run file (all its parts) -> records in time order, every byte checked.

A finished file (it ends with the MCAP magic) is verified before anything is returned: its
data-section CRC and summary CRC must match, else ``RunFileError``. An unfinished file (a
killed recorder) is read record by record, each chunk checked against its CRC, up to the
first incomplete record: ``truncated`` then says where the intact part ends. A complete
record that fails its check is corruption (``RunFileError``), never a truncation. Files that
are not MCAP, or another tool's MCAP (profile not ``saguri``), are rejected.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from shared.contract import codec
from shared.contract import messages as m
from shared.contract.keys import intersects, key_chunks
from shared.recording import format as f

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 20
_DATA_END_LEN = 1 + 8 + 4
MAX_RECORD = 1 << 30
_KNOWN = {int(o) for o in Opcode}


@dataclass(frozen=True)
class Record:
    key: str
    payload: bytes  # the original bus bytes
    log_time_ns: int  # receive time
    publish_time_ns: int  # header stamp_ns
    sequence: int  # header seq (mod 2**32)
    message_type: str | None  # e.g. "BeliefMsg"; None for a key off the contract

    def decode(self) -> m.Message:
        if self.message_type is None:
            raise f.RunFileError(f"key {self.key!r} has no contract message type")
        return codec.decode(self.payload, m.MESSAGE_TYPES[self.message_type])


def _parse(cls, body: bytes, what: str, offset: int):
    try:
        stream = ReadDataStream(io.BytesIO(body))
        return cls.read(stream, len(body)) if cls is Message else cls.read(stream)
    except Exception as e:
        raise f.RunFileError(f"corrupt {what} record at byte {offset}: {e}") from None


class RunFile:
    """One file of a run. ``meta``/``end``/``models`` are filled as ``records()`` reads."""

    def __init__(self, path: str | Path, verify: bool = True):
        self.path = Path(path)
        try:
            self.size = self.path.stat().st_size
        except FileNotFoundError:
            raise f.RunFileError(f"run file {self.path} not found") from None
        with open(self.path, "rb") as fh:
            head = fh.read(8)
            if head != MAGIC:
                if MAGIC.startswith(head):
                    raise f.EmptyRunFile(f"{self.path} is not an MCAP file (it stops inside "
                                         f"the magic, {self.size} bytes: empty or cut at once)")
                raise f.RunFileError(f"{self.path} is not an MCAP file (bad magic)")
            fh.seek(max(0, self.size - 8))
            self.complete = self.size >= 8 + _DATA_END_LEN + _FOOTER_LEN + 8 and \
                fh.read(8) == MAGIC
        self.truncated = ""  # "" or where and why the intact part ends
        self._unfinished = ""
        self._tail_known = False
        self.meta: dict[str, Any] = {}
        self.end: dict[str, Any] | None = None
        self.model_info: dict[str, dict] = {}
        self.models: dict[str, bytes] = {}  # model id -> encoded ModelReply
        self.n_records = 0
        self.first_log_ns = self.last_log_ns = None  # receive times of its first/last record
        self._crc = zlib.crc32(MAGIC)
        self.data_end = self.size
        with open(self.path, "rb") as fh:  # the header first: reject foreign files at once
            fh.seek(8)
            complete, self.complete = self.complete, False
            first = self._next(fh, 8)
            if first is not None:  # the run metadata is written right after the header
                second = self._next(fh, 8 + 9 + len(first[1]))
                if second is not None and second[0] == Opcode.METADATA:
                    self._side_record(*second)
            self.complete = complete
            self.truncated = ""
        if first is None:
            raise f.EmptyRunFile(f"{self.path}: truncated before its MCAP header")
        self._check_header(*first)
        if self.complete and verify:
            self.data_end = self._verify()
        if not self.complete:
            self.truncated = self._unfinished = (
                f"{self.path.name}: truncated: unfinished (no summary or footer: its writer "
                f"was stopped before finishing it, e.g. killed); read up to its first "
                f"incomplete record")

    def _verify(self) -> int:
        """Check the data-section and summary CRCs of a finished file; the DataEnd offset."""
        with open(self.path, "rb") as fh:
            footer_at = self.size - 8 - _FOOTER_LEN
            fh.seek(footer_at)
            raw = fh.read(_FOOTER_LEN)
            op, length, summary_start, _, summary_crc = struct.unpack("<BQQQI", raw)
            if op != Opcode.FOOTER or length != 20:
                raise f.RunFileError(f"{self.path}: corrupt footer")
            data_end = (summary_start or footer_at) - _DATA_END_LEN
            if not 8 <= data_end <= footer_at - _DATA_END_LEN:
                raise f.RunFileError(f"{self.path}: corrupt footer (summary offset)")
            fh.seek(data_end)
            op, length, data_crc = struct.unpack("<BQI", fh.read(_DATA_END_LEN))
            if op != Opcode.DATA_END or length != 4 or data_crc == 0:
                raise f.RunFileError(f"{self.path}: corrupt or missing data-section CRC")
            fh.seek(0)
            crc, left = 0, data_end
            while left:
                block = fh.read(min(left, 1 << 20))
                crc, left = zlib.crc32(block, crc), left - len(block)
            if crc != data_crc:
                raise f.RunFileError(f"{self.path}: corrupt (data-section CRC mismatch)")
            fh.seek(summary_start or footer_at)
            tail = fh.read(footer_at + 1 + 8 + 16 - (summary_start or footer_at))
            if summary_crc and zlib.crc32(tail) != summary_crc:
                raise f.RunFileError(f"{self.path}: corrupt (summary CRC mismatch)")
        return data_end

    def _next(self, fh, offset: int) -> tuple[int, bytes, int] | None:
        """(opcode, body, offset) of the record at ``offset``; None past the data section
        or at an incomplete record (then ``truncated`` says so)."""
        if offset >= self.data_end:
            return None
        prefix = fh.read(9)
        if len(prefix) < 9:
            return self._cut(offset, "an incomplete record prefix")
        op, length = struct.unpack("<BQ", prefix)
        if op not in _KNOWN or op == 0:
            raise f.RunFileError(f"{self.path}: corrupt record (opcode {op:#x}) at byte "
                                 f"{offset}")
        if length > MAX_RECORD:
            raise f.RunFileError(f"{self.path}: corrupt record length {length} at byte {offset}")
        body = fh.read(length)
        if len(body) < length:
            return self._cut(offset, f"an incomplete {Opcode(op).name} record")
        if op == Opcode.DATA_END and not self.complete:  # the summary after it was cut
            crc = struct.unpack("<I", body[:4])[0] if length >= 4 else 0
            if crc != self._crc:
                raise f.RunFileError(f"{self.path}: corrupt (data-section CRC mismatch)")
            self.truncated = (f"{self.path.name}: the summary after byte {offset} is "
                              f"truncated or damaged; the data section is complete and intact")
            self._tail_known = True
            return None
        self._crc = zlib.crc32(body, zlib.crc32(prefix, self._crc))
        if self.complete and offset + 9 + length > self.data_end:
            raise f.RunFileError(f"{self.path}: corrupt record overruns the data section")
        return op, body, offset

    def _cut(self, offset: int, what: str):
        if self.complete:
            raise f.RunFileError(f"{self.path}: corrupt: {what} at byte {offset}")
        self.truncated = (f"{self.path.name}: truncated at byte {offset} of {self.size} "
                          f"({what}); everything before it is intact")
        self._tail_known = True
        return None

    def _check_header(self, op: int, body: bytes, offset: int) -> None:
        if op != Opcode.HEADER:
            raise f.RunFileError(f"{self.path}: first record is not an MCAP header")
        header = _parse(Header, body, "Header", offset)
        if header.profile != f.PROFILE:
            raise f.RunFileError(f"{self.path} is an MCAP file of another tool (profile "
                                 f"{header.profile!r}), not a Saguri run")

    def records(self) -> Iterator[Record]:
        channels: dict[int, Channel] = {}
        schemas: dict[int, str] = {}
        last = 0
        self._crc = zlib.crc32(MAGIC)
        self._tail_known = False
        with open(self.path, "rb") as fh:
            fh.seek(8)
            offset = 8
            while (item := self._next(fh, offset)) is not None:
                op, body, at = item
                offset = at + 9 + len(body)
                if at == 8:  # the header, checked on opening
                    continue
                if op == Opcode.CHUNK:
                    chunk = _parse(Chunk, body, "Chunk", at)
                    if chunk.uncompressed_crc == 0:
                        raise f.RunFileError(f"{self.path}: chunk at byte {at} has no CRC")
                    try:
                        inner = breakup_chunk(chunk, validate_crc=True)
                    except Exception as e:
                        raise f.RunFileError(f"{self.path}: corrupt chunk at byte {at}: "
                                             f"{e}") from None
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                    raise f.RunFileError(f"{self.path}: record outside a chunk at byte {at}")
                else:
                    self._side_record(op, body, at)
                    continue
                for rec in inner:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        if rec.schema_id and rec.schema_id not in schemas:
                            raise f.RunFileError(f"{self.path}: channel {rec.topic!r} names "
                                                 f"an unknown schema")
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            raise f.RunFileError(f"{self.path}: message on an unknown "
                                                 f"channel at byte {at}")
                        if rec.log_time < last:
                            raise f.RunFileError(f"{self.path}: records out of time order")
                        last = self.last_log_ns = rec.log_time
                        if self.first_log_ns is None:
                            self.first_log_ns = last
                        self.n_records += 1
                        name = schemas.get(ch.schema_id, "")
                        yield Record(ch.topic, rec.data, rec.log_time, rec.publish_time,
                                     rec.sequence, name.removeprefix(f.SCHEMA_PREFIX) or None)
        if not self.complete and not self._tail_known:
            self.truncated = (f"{self.path.name}: truncated after byte {offset}: unfinished "
                              f"(no summary or footer: its writer was stopped, e.g. killed, "
                              f"after its last complete record); everything in it is intact")

    def _side_record(self, op: int, body: bytes, at: int) -> None:
        if op == Opcode.METADATA:
            md = _parse(Metadata, body, "Metadata", at)
            if md.name.startswith("saguri."):
                values = f.unpack_meta(md.name, md.metadata)
                if md.name == f.META_RUN:
                    self.meta = values
                elif md.name == f.META_END:
                    self.end = values
                elif md.name == f.META_MODEL:
                    self.model_info[str(values.get("model_id"))] = values
        elif op == Opcode.ATTACHMENT:
            if len(body) < 4 or zlib.crc32(body[:-4]) != struct.unpack("<I", body[-4:])[0]:
                raise f.RunFileError(f"{self.path}: corrupt attachment at byte {at}")
            att = _parse(Attachment, body, "Attachment", at)
            if att.name.startswith("model/"):
                self.models[att.name.removeprefix("model/").removesuffix(".msgpack")] = \
                    att.data
        # MessageIndex and others: indexes only, rebuilt from the data when needed


class RunReader:
    """All parts of a run (``format.run_parts``: rotated parts and the segments of restarted
    recorders) read in order as one stream of records. A part cut before its header (its
    writer killed at once) holds nothing and is skipped, with a note in ``truncated``."""

    def __init__(self, path: str | Path):
        self.files: list[RunFile] = []
        self.empty: list[str] = []
        for p in f.run_parts(path):
            try:
                self.files.append(RunFile(p))
            except f.EmptyRunFile as e:
                self.empty.append(str(e))
        if not self.files:
            raise f.EmptyRunFile(self.empty[0])

    @property
    def meta(self) -> dict[str, Any]:
        return self.files[0].meta

    @property
    def truncations(self) -> list[str]:
        """Where and why each file of the run stops short (empty if every file is whole)."""
        return [x.truncated for x in self.files if x.truncated] + self.empty

    @property
    def truncated(self) -> str:
        return "; ".join(self.truncations)

    @property
    def segments(self) -> list[dict[str, Any]]:
        """One entry per writer that wrote the run: its parts and whether it finished (known
        once the records have been read)."""
        out: dict[int, dict[str, Any]] = {}
        for x in self.files:
            seg = out.setdefault(int(x.meta.get("segment", 0)), {"parts": [], "end": None})
            seg["parts"].append(x.path.name)
            seg["end"] = x.end
        return [{"segment": k, "parts": v["parts"], "finished": v["end"] is not None,
                 "reason": (v["end"] or {}).get("reason", "unfinished")}
                for k, v in sorted(out.items())]

    @property
    def models(self) -> dict[str, bytes]:
        return {k: v for x in self.files for k, v in x.models.items()}

    @property
    def end(self) -> dict[str, Any] | None:
        return self.files[-1].end

    @property
    def gaps(self) -> list[tuple[int, int]]:
        """(last receive time of a segment, first of the next): where no writer was
        recording (a recorder restart). Known once the records have been read."""
        spans: dict[int, list[int]] = {}
        for x in self.files:
            if x.first_log_ns is None:
                continue
            span = spans.setdefault(int(x.meta.get("segment", 0)), [x.first_log_ns, 0])
            span[1] = x.last_log_ns
        ordered = [spans[k] for k in sorted(spans)]
        return [(a[1], b[0]) for a, b in zip(ordered, ordered[1:], strict=False)]

    def records(self, keys: Iterable[str] | None = None) -> Iterator[Record]:
        """Every record in time order (optionally only on ``keys``: key expressions)."""
        # a bad expression fails (KeyExprError naming it) before any record is read
        exprs = None if keys is None else [k for k in keys if key_chunks(k)]
        for x in self.files:
            for rec in x.records():
                if exprs is None or any(intersects(e, rec.key) for e in exprs):
                    yield rec

    def read_all(self, keys: Iterable[str] | None = None) -> list[Record]:
        return list(self.records(keys))


def read_run(path: str | Path, keys: Iterable[str] | None = None) -> tuple[list[Record],
                                                                          RunReader]:
    """All records of a run and its reader (``truncated``, ``meta``, ``models``, ...)."""
    reader = RunReader(path)
    return reader.read_all(keys), reader
