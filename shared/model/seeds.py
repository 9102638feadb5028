"""Deterministic seed derivation, stable across processes and hosts.

Every random choice of an episode (recognition, hypothetical observations, random policy)
draws from a seed derived from (base seed, step, purpose), so that a distributed agent running
the same computation in another process reproduces the in-process reference exactly.
Strings are hashed with SHA-256 (Python's ``hash()`` is salted per process and must never be used).
"""

from __future__ import annotations

import hashlib

import numpy as np

from shared.model.errors import ModelError

_INT_TAG = 1
_STR_TAG = 2


def _zigzag(value: int) -> int:
    # SeedSequence takes non-negative entropy; map ..., -1, 0, 1, ... to 1, 0, 2, ...
    return 2 * value if value >= 0 else -2 * value - 1


def derive_seed(base: int, *labels: int | str) -> int:
    """A 63-bit seed derived from `base` and `labels` (ints or strings) via numpy's SeedSequence.

    Distinct label tuples give independent streams; the type of each label matters
    (``1`` and ``"1"`` give different seeds). The result fits an int64 and a JSON number.
    """
    if isinstance(base, bool) or not isinstance(base, (int, np.integer)):
        raise ModelError(f"base must be an int, got {type(base).__name__}")
    entropy = [_zigzag(int(base))]
    for i, label in enumerate(labels):
        if isinstance(label, str):
            digest = hashlib.sha256(label.encode("utf-8")).digest()
            entropy += [_STR_TAG, int.from_bytes(digest[:16], "little")]
        elif isinstance(label, (int, np.integer)) and not isinstance(label, bool):
            entropy += [_INT_TAG, _zigzag(int(label))]
        else:
            raise ModelError(f"labels[{i}] must be an int or a str, got {type(label).__name__}")
    state = np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint64)[0]
    return int(state >> np.uint64(1))
