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
import re
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import msgpack
import msgspec
import numpy as np

from shared.contract.errors import ContractError
from shared.contract.limits import check_structure
from shared.contract.messages import MESSAGE_TYPES, SCHEMA_VERSION, Message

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
_PATH = re.compile(r"^(.*) - at `\$(.*)`$", re.S)
_UNKNOWN_FIELD = re.compile(r"^Object contains unknown field `(.*)`$", re.S)


def encode(msg: Message) -> bytes:
    if not isinstance(msg, Message):
        raise ContractError("", f"not a contract message: {type(msg).__name__}")
    try:
        return _encoder.encode(msg)
    except ContractError:
        raise
    except (TypeError, ValueError, OverflowError) as e:
        raise ContractError("", f"cannot encode {type(msg).__name__}: {e}") from e


def _field(path: str, cause: BaseException | None) -> str:
    path = path.lstrip(".")
    inner = getattr(cause, "field", "")
    return ".".join(p for p in (path, inner) if p)


_STEP = re.compile(r"\.([A-Za-z_]\w*)|\[(\d+)\]|(\[\.\.\.\])")


def _name_map_keys(data, dec, path: str, error: str) -> str:
    """msgspec names a bad map value ``[...]``; find its key by decoding the message again with
    that map cut down to one entry at a time (only on the error path; bounded by the input)."""
    try:
        root = msgpack.unpackb(bytes(data), raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - the original error stands
        return path
    node, named, done = root, "", 0
    for step in _STEP.finditer(path):
        attr, index, is_map = step.groups()
        try:
            if attr is not None:
                node, named = node[attr], f"{named}.{attr}"
            elif index is not None:
                node, named = node[int(index)], f"{named}[{index}]"
            else:
                key = _bad_key(root, node, dec, error)
                if key is None:
                    return path
                node, named = node[key], f"{named}.{key}" if isinstance(key, str) else (
                    f"{named}[{key!r}]")
        except (KeyError, IndexError, TypeError):
            return path
        done = step.end()
    return named + path[done:]


def _bad_key(root, mapping, dec, error: str):
    """The first key whose entry alone reproduces the same error."""
    if not isinstance(mapping, dict):
        return None
    full = dict(mapping)
    try:
        for key, value in full.items():
            mapping.clear()
            mapping[key] = value
            try:
                dec.decode(msgpack.packb(root, use_bin_type=True))
            except msgspec.ValidationError as e:
                if str(e) == error:
                    return key
        return None
    finally:
        mapping.clear()
        mapping.update(full)


def _type_name(cls: Any) -> str:
    return getattr(cls, "__name__", "contract")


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
        raise _named(e, data, dec, cls) from None
    except msgspec.DecodeError as e:
        raise ContractError("", f"not a valid msgpack message: {e}") from None
    except ContractError:
        raise
    except Exception as e:  # noqa: BLE001 - a validator's own bug must not escape as a crash
        raise ContractError("", f"undecodable {_type_name(cls)} ({type(e).__name__}: {e})"
                            ) from None
    if known is not None:
        try:
            known.check(msg)
        except ContractError:
            raise
        except Exception as e:  # noqa: BLE001 - as above
            raise ContractError("", f"cannot check the names of {_type_name(cls)} "
                                f"({type(e).__name__}: {e})") from None
    return msg


def _named(e: msgspec.ValidationError, data, dec, cls) -> ContractError:
    """msgspec's validation error as a ``ContractError`` naming the field (dotted path)."""
    cause = e.__cause__
    match = _PATH.match(str(e))
    text, path = (match.group(1), match.group(2)) if match else (str(e), "")
    unknown = _UNKNOWN_FIELD.match(text)
    if isinstance(cause, ContractError):
        text = cause.detail
    elif unknown:
        path = f"{path}.{unknown.group(1)}"
        text = (f"unknown field {unknown.group(1)!r} (not in schema {SCHEMA_VERSION} of "
                f"the contract)")
    elif path == ".type" and text.startswith("Invalid value"):
        text = f"message type {text[len('Invalid value '):]} is not {_type_name(cls)}"
    elif not path:
        text = f"not a {_type_name(cls)} message: {text}"
    code = getattr(cause, "code", "too_large" if "exceeds" in text else "bad_request")
    if "[...]" in path:
        try:
            path = _name_map_keys(data, dec, path, str(e))
        except Exception:  # noqa: BLE001 - naming the key is best effort; the error stands
            pass
    return ContractError(_field(path, cause), text, code)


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
