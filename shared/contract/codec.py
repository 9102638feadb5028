"""msgpack encoding and validating decoding of the contract's messages.

Wire format (readable by any msgpack library):
- a message is a map with ``"type"`` (e.g. ``"plan_query"``), ``"header"`` and its fields;
- an array is a map ``{"dtype": str, "shape": [int, ...], "data": bin}``: C order, little
  endian, dtype one of ``DTYPES``, at most ``MAX_ARRAY_BYTES`` of data;
- a whole message is at most ``MAX_MESSAGE_BYTES``.

``decode`` turns every problem (garbage bytes, nesting or size beyond ``limits``, wrong type,
a field the contract does not have, a schema newer than ``SCHEMA_VERSION``, bad dtype, NaN,
unnormalised probabilities, names unknown to the world/model) into a ``ContractError`` naming
the field; no input makes it raise anything else.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgspec
import numpy as np

from shared.contract.errors import ContractError
from shared.contract.fieldnames import named_error, type_name
from shared.contract.limits import check_structure
from shared.contract.messages import MESSAGE_TYPES, Message

DTYPES = frozenset({"bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64",
                    "int64", "float32", "float64"})
MAX_ARRAY_BYTES = 64 * 2**20
MAX_MESSAGE_BYTES = 128 * 2**20
MAX_NDIM = 6

M = TypeVar("M", bound=Message)


def encode_array(a: np.ndarray) -> dict:
    name = a.dtype.name
    if name not in DTYPES:
        raise ContractError("", f"dtype {a.dtype} is not allowed on the wire (allowed: "
                            f"{', '.join(sorted(DTYPES))})")
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    if a.nbytes > MAX_ARRAY_BYTES:
        raise ContractError("", f"array of {a.nbytes} bytes exceeds {MAX_ARRAY_BYTES}",
                            "too_large")
    return {"dtype": name, "shape": list(a.shape), "data": a.tobytes()}


def decode_array(obj: Any) -> np.ndarray:
    """A wire array map -> read-only numpy array (no copy)."""
    if not isinstance(obj, dict):
        raise TypeError(f"expected an array map {{dtype, shape, data}}, got {type(obj).__name__}")
    extra = set(obj) - {"dtype", "shape", "data"}
    if extra or len(obj) != 3:
        raise TypeError("array map must have exactly the keys dtype, shape, data")
    dtype, shape, data = obj["dtype"], obj["shape"], obj["data"]
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise ValueError(f"array dtype {dtype!r} is not allowed")
    if (not isinstance(shape, list | tuple) or len(shape) > MAX_NDIM
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                       for s in shape)):
        raise ValueError(f"array shape {shape!r} is not a list of <= {MAX_NDIM} sizes")
    if not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError("array data must be bytes")
    dt = np.dtype(dtype).newbyteorder("<")
    n = 1
    for s in shape:
        n *= s
    if n * dt.itemsize > MAX_ARRAY_BYTES:
        raise ValueError(f"array of {n * dt.itemsize} bytes exceeds {MAX_ARRAY_BYTES}")
    if len(data) != n * dt.itemsize:
        raise ValueError(f"array data has {len(data)} bytes, shape {list(shape)} of {dtype} "
                         f"needs {n * dt.itemsize}")
    return np.frombuffer(data, dtype=dt).reshape(shape).astype(dt.newbyteorder("="), copy=False)


def _enc_hook(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return encode_array(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _dec_hook(tp: type, obj: Any) -> Any:
    if tp is np.ndarray:
        return decode_array(obj)
    raise NotImplementedError(tp)


_encoder = msgspec.msgpack.Encoder(enc_hook=_enc_hook)
_decoders: dict[Any, msgspec.msgpack.Decoder] = {}


def encode(msg: Message) -> bytes:
    if not isinstance(msg, Message):
        raise ContractError("", f"not a contract message: {type(msg).__name__}")
    try:
        return _encoder.encode(msg)
    except ContractError:
        raise
    except (TypeError, ValueError, OverflowError) as e:
        raise ContractError("", f"cannot encode {type(msg).__name__}: {e}") from e


def decode(data: bytes | bytearray | memoryview, cls: type[M] | Any,
           known: Known | None = None, max_bytes: int = MAX_MESSAGE_BYTES) -> M:
    """Decode ``data`` into ``cls`` (a message type, or a union of them), fully validated.
    ``max_bytes``: the largest payload accepted (e.g. the key's ``keys.payload_limits``),
    checked before anything is decoded."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ContractError("", f"payload must be bytes, got {type(data).__name__}")
    limit = min(max_bytes, MAX_MESSAGE_BYTES)
    if len(data) > limit:
        raise ContractError("", f"message of {len(data)} bytes exceeds {limit}", "too_large")
    check_structure(data)
    dec = _decoders.get(cls)
    if dec is None:
        dec = _decoders[cls] = msgspec.msgpack.Decoder(cls, dec_hook=_dec_hook)
    try:
        msg = dec.decode(data)
    except msgspec.ValidationError as e:
        raise named_error(e, data, dec, cls) from None
    except msgspec.DecodeError as e:
        raise ContractError("", f"not a valid msgpack message: {e}") from None
    except ContractError:
        raise
    except Exception as e:  # noqa: BLE001 - a validator's own bug must not escape as a crash
        raise ContractError("", f"undecodable {type_name(cls)} ({type(e).__name__}: {e})"
                            ) from None
    if known is not None:
        try:
            known.check(msg)
        except ContractError:
            raise
        except Exception as e:  # noqa: BLE001 - as above
            raise ContractError("", f"cannot check the names of {type_name(cls)} "
                                f"({type(e).__name__}: {e})") from None
    return msg


def decode_any(data: bytes) -> Message:
    """Decode any contract message (dispatching on its ``type`` tag)."""
    return decode(data, ANY_MESSAGE)


ANY_MESSAGE = functools.reduce(operator.or_, MESSAGE_TYPES.values())  # tagged union


def _names(msg: Any, path: str) -> list[tuple[str, str]]:
    """(field path, name) pairs found at a dotted ``path`` (str, list items, or dict keys)."""
    head, _, rest = path.partition(".")
    value = getattr(msg, head, None)
    if rest:
        return [(f"{head}.{f}", n) for f, n in _names(value, rest)] if value is not None else []
    if value is None:
        return []
    if isinstance(value, str):
        return [(head, value)]
    if isinstance(value, Mapping):
        return [(f"{head}.{k}", k) for k in value]
    return [(f"{head}[{i}]", n) for i, n in enumerate(value)]


@dataclass(frozen=True)
class Known:
    """Names and sizes a receiver accepts: the world's actions, the model's modalities with
    their vocabulary sizes, the number of categories (C+1 columns of a belief)."""

    actions: Collection[str] | None = None
    modalities: Collection[str] | None = None
    vocab: Mapping[str, int] = field(default_factory=dict)
    n_columns: int | None = None  # C + 1

    @classmethod
    def of_model(cls, params, actions: Collection[str] | None = None) -> Known:
        """What a holder of ``params`` (a ``ModelParams``) accepts: its modalities, their
        vocabulary sizes, its C+1 categories, and ``actions`` if given."""
        return cls(actions=None if actions is None else set(actions),
                   modalities=set(params.modalities),
                   vocab={mod: ph.shape[1] for mod, ph in zip(params.modalities, params.phi,
                                                               strict=True)},
                   n_columns=params.n_categories + 1)

    def check(self, msg: Message) -> None:
        for allowed, what, paths in ((self.actions, "action", msg.ACTION_FIELDS),
                                     (self.modalities, "modality", msg.MODALITY_FIELDS)):
            if allowed is None:
                continue
            for p in paths:
                for f, n in _names(msg, p):
                    if n not in allowed:
                        raise ContractError(f, f"unknown {what} {n!r} (known: "
                                            f"{', '.join(sorted(allowed))})", "unknown_name")
        for f in ("observation",):
            for m, c in (getattr(msg, f, None) or {}).items():
                if m in self.vocab and c.shape[0] != self.vocab[m]:
                    raise ContractError(f"{f}.{m}", f"has {c.shape[0]} bins, the model's "
                                        f"vocabulary has {self.vocab[m]}")
        counts = getattr(msg, "counts", None)
        if counts is not None and getattr(msg, "modality", None) in self.vocab:
            if counts.shape[0] != self.vocab[msg.modality]:
                raise ContractError("counts", f"has {counts.shape[0]} bins, the model's "
                                    f"vocabulary has {self.vocab[msg.modality]}")
        b = getattr(msg, "belief", None)
        if self.n_columns is not None and b is not None:
            if b.posterior.shape[0] != self.n_columns:
                raise ContractError("belief.posterior", f"has {b.posterior.shape[0]} "
                                    f"categories, the model has {self.n_columns}")
