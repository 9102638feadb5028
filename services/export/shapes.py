"""The JSON messages of a Foxglove export: typed structs, so each channel's JSON Schema is
generated from the same type that encodes its messages (they cannot disagree).

Beliefs, decisions, bags and raw sensing get flat, plottable shapes (``posterior[k]``,
``gains.<action>.value``, ``map_probability``, ...); every other contract message is exported
as it is on the wire, its arrays as ``Stream`` maps. Camera frames are not here: they go to
``foxglove.RawImage`` channels.
"""

from __future__ import annotations

import json
from functools import cache

import msgspec
import numpy as np

from shared import agentconfig
from shared.contract import messages as m

MAX_VALUES = 65536  # arrays up to this many elements (a shake's sound) carry their values


class Timestamp(msgspec.Struct):
    """Foxglove's time: the header's wall-clock stamp."""

    sec: int
    nsec: int


class Estimate(msgspec.Struct):
    value: float
    stderr: float


class Stream(msgspec.Struct):
    """An array: its values flattened in C order when it has at most ``MAX_VALUES``."""

    dtype: str
    shape: list[int]
    values: list[float | None] | None  # None: too large, or a NaN/inf element
    min: float | None
    max: float | None
    mean: float | None


class BeliefOut(msgspec.Struct):
    timestamp: Timestamp
    header: m.Header
    model_id: str
    object_id: str
    observed: list[str]
    posterior: list[float]  # P(category k | observations), k = 0..C (C: a new category)
    categories: list[str]  # the name of each posterior entry
    map_category: int
    map_name: str
    map_probability: float
    entropy: float  # nats
    n_particles: int


class DecisionOut(msgspec.Struct):
    timestamp: Timestamp
    header: m.Header
    action: str  # "stop" when the planner stopped
    stop: bool
    policy: str
    reason: str
    gains: dict[str, Estimate]  # candidate action -> information gain (nats)
    best_gain: float
    remaining: Estimate  # expected remaining divergence (nats)
    n_evals: int
    compute_ms: float
    model_id: str


class FeaturesOut(msgspec.Struct):
    timestamp: Timestamp
    header: m.Header
    object_id: str
    action: str
    modality: str
    counts: list[int]
    total: int


class RawOut(msgspec.Struct):
    timestamp: Timestamp
    header: m.Header
    object_id: str
    action: str
    modality: str
    duration_s: float
    images: list[str]  # topics of this sensing's camera frames (foxglove.RawImage)
    streams: dict[str, Stream]  # every other sensor stream


def timestamp(h: m.Header) -> Timestamp:
    return Timestamp(sec=h.stamp_ns // 1_000_000_000, nsec=h.stamp_ns % 1_000_000_000)


def stream(a: np.ndarray) -> Stream:
    x = a.astype(np.float64).ravel()
    finite = x[np.isfinite(x)]
    stats = (float(finite.min()), float(finite.max()), float(finite.mean())) if finite.size \
        else (None, None, None)
    values = [float(v) if np.isfinite(v) else None for v in x] if x.size <= MAX_VALUES \
        else None
    return Stream(a.dtype.name, list(a.shape), values, *stats)


def category_names(n: int, names: list[str] | None = None) -> list[str]:
    """Names of the ``n`` posterior entries: the given ones, else ``c0, c1, ...`` and
    ``new`` for the last (as ``shared.agentconfig.category_names`` without a train.json)."""
    if names and len(names) == n:
        return list(names)
    return agentconfig.category_names({}, n - 1)


def belief(b: m.BeliefMsg, names: list[str] | None = None) -> BeliefOut:
    p = b.belief.posterior
    k = int(np.argmax(p))
    nz = p[p > 0]
    cats = category_names(p.shape[0], names)
    return BeliefOut(timestamp(b.header), b.header, b.model_id, b.object_id,
                     list(b.belief.observed), [float(x) for x in p], cats, k, cats[k],
                     float(p[k]), float(-(nz * np.log(nz)).sum()),
                     int(b.belief.particles.shape[0]))


def decision(d: m.Decision) -> DecisionOut:
    gains = {a: Estimate(g.value, g.stderr) for a, g in d.gains.items()}
    return DecisionOut(timestamp(d.header), d.header, d.action or "stop", d.action is None,
                       d.policy, d.reason, gains, max((g.value for g in gains.values()),
                                                      default=0.0),
                       Estimate(d.remaining.value, d.remaining.stderr), d.n_evals,
                       d.compute_ms, d.model_id)


def features(f: m.Features) -> FeaturesOut:
    return FeaturesOut(timestamp(f.header), f.header, f.object_id, f.action, f.modality,
                       [int(c) for c in f.counts], int(f.counts.sum()))


def raw(r: m.RawSensing, image_topics: list[str], image_streams: set[str]) -> RawOut:
    return RawOut(timestamp(r.header), r.header, r.object_id, r.action, r.modality,
                  r.duration_s, image_topics,
                  {k: stream(a) for k, a in r.data.items() if k not in image_streams})


def _hook(obj):
    if isinstance(obj, np.ndarray):
        return stream(obj)
    raise TypeError(f"cannot export {type(obj).__name__}")


def to_builtins(obj: msgspec.Struct) -> dict:
    """A struct (an ``*Out`` shape or any contract message) as JSON-ready values."""
    return msgspec.to_builtins(obj, enc_hook=_hook)


def _schema_hook(tp):
    if tp is np.ndarray:
        return _plain_schema(Stream)
    raise NotImplementedError(tp)


def _inline(node, defs: dict):
    """Replace every ``$ref`` by the definition it names (the schemas have no cycles)."""
    if isinstance(node, dict):
        ref = node.get("$ref")
        if ref is not None:
            return _inline(defs[ref.rsplit("/", 1)[-1]], defs)
        return {k: _inline(v, defs) for k, v in node.items() if k != "$defs"}
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


def _plain_schema(tp: type) -> dict:
    raw_schema = msgspec.json.schema(tp, schema_hook=_schema_hook)
    return _inline(raw_schema, raw_schema.get("$defs", {}))


@cache
def schema(tp: type) -> str:
    """The self-contained JSON Schema (no ``$ref``) of an ``*Out`` shape or a message type."""
    return json.dumps({"$schema": "https://json-schema.org/draft/2020-12/schema",
                       **_plain_schema(tp)}, sort_keys=True)
