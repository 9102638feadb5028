"""msgspec's validation errors as ``ContractError``s naming the field by its dotted path from
the message root (``belief.posterior``, ``observation.v``, ``header.priority``)."""

from __future__ import annotations

import re
from typing import Any

import msgpack
import msgspec

from shared.contract.errors import ContractError
from shared.contract.messages import SCHEMA_VERSION

_PATH = re.compile(r"^(.*) - at `\$(.*)`$", re.S)
_UNKNOWN_FIELD = re.compile(r"^Object contains unknown field `(.*)`$", re.S)


def type_name(cls: Any) -> str:
    return getattr(cls, "__name__", "contract")


def named_error(e: msgspec.ValidationError, data, dec, cls) -> ContractError:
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
        text = f"message type {text[len('Invalid value '):]} is not {type_name(cls)}"
    elif not path:
        text = f"not a {type_name(cls)} message: {text}"
    code = getattr(cause, "code", "too_large" if "exceeds" in text else "bad_request")
    if "[...]" in path:
        try:
            path = _name_map_keys(data, dec, path, str(e))
        except Exception:  # noqa: BLE001 - naming the key is best effort; the error stands
            pass
    return ContractError(_field(path, cause), text, code)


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
