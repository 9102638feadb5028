"""Value checks the messages run on construction and on decoding (``__post_init__``).

Each raises ``ContractError`` naming the field; arrays are returned normalised (float64 for
probabilities and real values, int64 for counts) so services never see another dtype.
"""

from __future__ import annotations

import math

import numpy as np

from shared.contract.errors import ContractError
from shared.limits import Limit

PROB_TOL = 1e-6


def array(field: str, a, ndim: int | None = None) -> np.ndarray:
    if not isinstance(a, np.ndarray):
        raise ContractError(field, f"expected an array, got {type(a).__name__}")
    if ndim is not None and a.ndim != ndim:
        raise ContractError(field, f"expected {ndim}-D array, got shape {a.shape}")
    return a


def real(field: str, a, ndim: int | None = None) -> np.ndarray:
    a = array(field, a, ndim)
    if a.dtype.kind not in "fiu":
        raise ContractError(field, f"expected a numeric array, got dtype {a.dtype}")
    out = a.astype(np.float64, copy=False)
    if not np.all(np.isfinite(out)):
        raise ContractError(field, "contains NaN or infinity")
    return out


def probabilities(field: str, a, ndim: int) -> np.ndarray:
    """Finite, non-negative, each row (last axis) sums to 1."""
    a = array(field, a, ndim)
    if a.dtype.kind != "f":
        raise ContractError(field, f"probabilities must be floats, got dtype {a.dtype}")
    p = real(field, a, ndim)
    if p.shape[-1] == 0:
        raise ContractError(field, "is empty")
    if np.any(p < 0):
        raise ContractError(field, "has negative probabilities")
    sums = p.sum(axis=-1)
    if not np.all(np.abs(sums - 1.0) <= PROB_TOL * max(1, p.shape[-1])):
        worst = float(np.max(np.abs(sums - 1.0)))
        raise ContractError(field, f"is not normalised (off by {worst:.3g})")
    return p


def counts(field: str, a) -> np.ndarray:
    """A bag of features: 1-D non-negative integer counts."""
    a = array(field, a, 1)
    if a.dtype.kind not in "iu":
        raise ContractError(field, f"counts must be integers, got dtype {a.dtype}")
    if a.dtype.kind == "i" and np.any(a < 0):
        raise ContractError(field, "has negative counts")
    if a.dtype == np.uint64 and np.any(a > np.iinfo(np.int64).max):
        raise ContractError(field, "count too large")
    return a.astype(np.int64, copy=False)


MAX_ACTION_S = 3600.0  # the longest a sensing action may take (seconds)


def number(field: str, x, minimum: float | None = None,
           maximum: float | None = None) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ContractError(field, f"expected a number, got {type(x).__name__}")
    if not math.isfinite(x):
        raise ContractError(field, "is NaN or infinite")
    if minimum is not None and x < minimum:
        raise ContractError(field, f"must be >= {minimum}, got {x}")
    if maximum is not None and x > maximum:
        raise ContractError(field, f"must be <= {maximum}, got {x}")
    return float(x)


INT64_MAX = 2**63 - 1  # every integer of the contract fits an int64 (numpy, rerun, MCAP)


def non_negative_int(field: str, x) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < 0:
        raise ContractError(field, f"must be a non-negative integer, got {x!r}")
    if x > INT64_MAX:
        raise ContractError(field, f"{x} does not fit a 64-bit signed integer", "too_large")
    return x


def key_chunk(field: str, x) -> str:
    """A name that becomes a key chunk (an action in raw/<action>, a modality in
    features/<modality>): lowercase snake_case, at most ``keys.MAX_CHUNK`` characters."""
    from shared.contract.keys import KeyExprError, chunk

    try:
        return chunk(x, field)
    except KeyExprError as e:
        raise ContractError(field, e.detail) from None


def within(field: str, x, limit: Limit):
    """``x`` if ``limit`` allows it (the one definition the configuration uses too)."""
    problem = limit.violation(x)
    if problem:
        raise ContractError(field, problem[1], problem[0])
    return x


def name(field: str, x) -> str:
    if not isinstance(x, str) or not x:
        raise ContractError(field, f"must be a non-empty string, got {x!r}")
    return x
