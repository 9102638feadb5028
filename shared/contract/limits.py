"""Limits checked on the raw bytes of a payload before anything decodes it.

msgspec decodes a typed message without recursion beyond the schema, but skipping an unknown
value, decoding an untyped payload (a header peek, a generic tool) or the error path recurse
into whatever nesting the bytes declare: ``b"\\x81\\xa1a" * 10000 + b"\\xc0"`` (30 KB) is a
RecursionError. ``check_structure`` walks the msgpack tokens iteratively and refuses, naming
the limit, nesting deeper than ``MAX_DEPTH``, more than ``MAX_ITEMS`` values, or a container
declaring more entries than the bytes left could hold (which would otherwise allocate for
them). Everything else (truncation, invalid bytes, types) is left to the decoder to report.
"""

from __future__ import annotations

import struct

from shared.contract.errors import ContractError

MAX_DEPTH = 16  # the contract's deepest value is 4 levels down (belief.particles.shape[0])
MAX_ITEMS = 4096  # values in one message (arrays travel as one bin value, not as items; the
# largest messages, a status or an episode event, hold about a hundred)

_U8, _U16, _U32 = struct.Struct(">B"), struct.Struct(">H"), struct.Struct(">I")
_LEN = {1: _U8, 2: _U16, 4: _U32}


def _table() -> list[tuple[int, int, int]]:
    """lead byte -> (fixed size after the lead byte, bytes of a length field, container kind:
    0 none, 1 array, 2 map; for fix-containers the count is in the lead byte)."""
    t = [(0, 0, 0)] * 256
    for b in range(0x00, 0x80):
        t[b] = (0, 0, 0)
    for b in range(0xe0, 0x100):
        t[b] = (0, 0, 0)
    for b in range(0xa0, 0xc0):  # fixstr
        t[b] = (b & 0x1f, 0, 0)
    for b in range(0x80, 0x90):
        t[b] = (0, 0, 2)
    for b in range(0x90, 0xa0):
        t[b] = (0, 0, 1)
    fixed = {0xc0: 0, 0xc2: 0, 0xc3: 0, 0xca: 4, 0xcb: 8, 0xcc: 1, 0xcd: 2, 0xce: 4, 0xcf: 8,
             0xd0: 1, 0xd1: 2, 0xd2: 4, 0xd3: 8, 0xd4: 2, 0xd5: 3, 0xd6: 5, 0xd7: 9, 0xd8: 17}
    for b, n in fixed.items():
        t[b] = (n, 0, 0)
    for b, n in {0xc4: 1, 0xc5: 2, 0xc6: 4, 0xd9: 1, 0xda: 2, 0xdb: 4}.items():  # bin, str
        t[b] = (0, n, 0)
    for b, n in {0xc7: 1, 0xc8: 2, 0xc9: 4}.items():  # ext: length, then a type byte
        t[b] = (1, n, 0)
    t[0xdc], t[0xdd], t[0xde], t[0xdf] = (0, 2, 1), (0, 4, 1), (0, 2, 2), (0, 4, 2)
    t[0xc1] = (-1, 0, 0)  # never used by msgpack
    return t


_TABLE = _table()


def check_structure(data: bytes | bytearray | memoryview, max_depth: int = MAX_DEPTH,
                    max_items: int = MAX_ITEMS) -> None:
    """Raise ``ContractError`` (code ``too_large``) if the msgpack value in ``data`` nests
    deeper than ``max_depth`` or holds more than ``max_items`` values."""
    buf = memoryview(data).cast("B") if not isinstance(data, bytes) else data
    end, pos, items = len(buf), 0, 0
    pending = [1]  # values still to read at each open nesting level
    while pending:
        if pending[-1] == 0:
            pending.pop()
            continue
        if pos >= end:
            return  # truncated: the decoder says so
        pending[-1] -= 1
        items += 1
        if items > max_items:
            raise ContractError("", f"message holds more than {max_items} values", "too_large")
        lead = buf[pos]
        pos += 1
        size, len_bytes, kind = _TABLE[lead]
        if size < 0:
            return  # invalid byte: the decoder says so
        n = lead & 0x0f if kind and not len_bytes else 0
        if len_bytes:
            if pos + len_bytes > end:
                return
            n = _LEN[len_bytes].unpack_from(buf, pos)[0]
            pos += len_bytes
        if not kind:
            pos += size + n
            continue
        count = n * kind  # a map holds two values per entry
        if count > end - pos:
            raise ContractError("", f"a container declares {n} entries but only {end - pos} "
                                "bytes follow", "bad_request")
        if count:
            if len(pending) > max_depth:
                raise ContractError("", f"message nests deeper than {max_depth} levels",
                                    "too_large")
            pending.append(count)
