"""Bus payloads as JSON values for people and scripts (``saguri echo``, ``saguri query``).

``message_json`` turns a decoded contract message into plain JSON values: small arrays become
lists, larger ones a summary (dtype, shape, min, max, mean). ``raw_json`` does the same for
any msgpack payload without the contract (bytes as base64), for off-contract keys or payloads
that do not validate.
"""

from __future__ import annotations

import base64
from typing import Any

import msgpack
import msgspec
import numpy as np

MAX_ITEMS = 32  # arrays with at most this many elements are printed whole


def summarise(a: np.ndarray, max_items: int = MAX_ITEMS) -> Any:
    """An array as a list (at most ``max_items`` elements, or always if negative) or as a
    summary map."""
    if max_items < 0 or a.size <= max_items:
        return a.tolist()
    out: dict[str, Any] = {"dtype": a.dtype.name, "shape": list(a.shape)}
    if a.size and a.dtype.kind in "biuf":
        x = a.astype(np.float64)
        finite = x[np.isfinite(x)]
        if finite.size:
            out.update(min=_num(finite.min()), max=_num(finite.max()),
                       mean=round(float(finite.mean()), 6))
        if finite.size < x.size:
            out["non_finite"] = int(x.size - finite.size)
    return out


def _num(x) -> int | float:
    x = float(x)
    return int(x) if x.is_integer() else round(x, 6)


def message_json(msg: msgspec.Struct, max_items: int = MAX_ITEMS) -> dict:
    """A contract message as a JSON-ready map (its ``type`` tag included)."""
    def hook(obj):
        if isinstance(obj, np.ndarray):
            return summarise(obj, max_items)
        if isinstance(obj, np.generic):
            return obj.item()
        raise TypeError(f"cannot show {type(obj).__name__}")

    return msgspec.to_builtins(msg, enc_hook=hook)


def _is_array(obj) -> bool:
    return (isinstance(obj, dict) and set(obj) == {"dtype", "shape", "data"}
            and isinstance(obj["data"], bytes))


def raw_json(payload: bytes, max_items: int = MAX_ITEMS) -> Any:
    """Any msgpack payload as JSON values: wire arrays summarised like ``summarise`` when
    they are well formed, other bytes as base64. Raises ``ValueError`` if it is not msgpack
    (or nests deeper, or holds more values, than any contract message: ``limits``)."""
    from shared.contract.limits import check_structure

    check_structure(payload)  # a ContractError, i.e. a ValueError, naming the limit
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as e:  # msgpack raises several unrelated types
        raise ValueError(f"not msgpack: {e}") from None
    return _plain(obj, max_items)


def _plain(obj, max_items: int):
    if _is_array(obj):
        from shared.contract.codec import decode_array

        try:
            return summarise(decode_array(obj), max_items)
        except (TypeError, ValueError):
            pass
    if isinstance(obj, dict):
        return {str(k): _plain(v, max_items) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v, max_items) for v in obj]
    if isinstance(obj, bytes):
        return base64.b64encode(obj).decode()
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj
