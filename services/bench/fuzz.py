"""Seeded, structure-aware fuzzing payloads for every key and query of a running stack.

Each target is a key with a valid message for it, built from the model the stack serves (its
modalities, vocabulary sizes, categories, model id) and the world's actions. A payload is
that message mutated: in its decoded msgpack tree (a value replaced by NaN, a negative or
huge count, a wrong type, deep nesting, a bad array map, a field dropped, an unknown field
added, the type tag or the header's schema or robot changed), in its bytes (flipped,
truncated, spliced), or replaced whole (the 10,000-deep nested map, garbage, another key's
message, a payload just over the key's size limit). A share of payloads are the valid
messages unchanged, so valid traffic flows during the fuzzing. The same seed gives the same
payloads.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from dataclasses import dataclass

import msgpack
import numpy as np

from shared.contract import encode, keys
from shared.contract import messages as m
from shared.contract.actions import action_map

NESTED = b"\x81\xa1a" * 10000 + b"\xc0"  # 30 KB of maps in maps
SOURCE = "fuzz/f0"
FIRST_EPISODE = 1000  # episodes of the valid seeds: far from the stack's own (1, 2, ...)


@dataclass(frozen=True)
class Target:
    key: str
    query: bool
    message: m.Message  # a valid message for the key

    @property
    def kind(self) -> str:
        return keys.kind_of(self.key)


@dataclass(frozen=True)
class Payload:
    target: Target
    data: bytes
    mutation: str  # "valid" for an unchanged valid message


def _bag(n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.integers(0, 6, n).astype(np.int64)


def targets(robot: str, model: m.ModelReply, services: list[str],
            allowed: set[str] | None = None) -> list[Target]:
    """One target per key (every action and modality, a made-up one of each, every service's
    status) and per query; ``allowed``: only these key kinds (e.g. what an ACL lets a peer
    do)."""
    rng = np.random.default_rng(0)
    mods = list(model.modalities)
    vocab = {mod: p.shape[1] for mod, p in zip(mods, model.phi, strict=True)}
    n_cat = model.beta.shape[0]
    act = action_map(mods, dict(model.action_modality))  # the world's actions
    first_act, first_mod = next(iter(act.items()))
    bag = {first_mod: _bag(vocab[first_mod], rng)}

    def h(step: int = 0) -> m.Header:
        return m.header(robot, SOURCE, FIRST_EPISODE, step)

    parts = rng.dirichlet(np.ones(n_cat), size=4)
    belief = m.BeliefState(observed=[first_mod], posterior=parts.mean(axis=0), particles=parts)
    out = []
    for a, mod in [*act.items(), ("made_up_action", first_mod)]:
        out.append(Target(keys.raw(robot, a), False, m.RawSensing(
            header=h(), object_id="object01", action=a, modality=mod, duration_s=1.0,
            data={"counts": _bag(vocab[mod], rng)})))
    for mod in [*mods, "made_up_modality"]:
        out.append(Target(keys.features(robot, mod), False, m.Features(
            header=h(), object_id="object01", action=first_act, modality=mod,
            counts=_bag(vocab.get(mod, 8), rng))))
    out += [
        Target(keys.belief(robot), False, m.BeliefMsg(header=h(), belief=belief,
                                                      model_id=model.model_id)),
        Target(keys.decision(robot), False, m.Decision(
            header=h(1), action=first_act, policy="greedy",
            gains={a: m.Gain(0.1, 0.01) for a in act}, remaining=m.Gain(0.5, 0.01),
            n_evals=len(act), compute_ms=1.0, model_id=model.model_id)),
        Target(keys.episode(robot), False, m.EpisodeEvent(
            header=h(), event="start", object_id="object01", seed=5, world="dataset",
            action_modality=act, action_duration={a: 1.0 for a in act}, initial=[first_act])),
        Target(keys.plan(robot), True, m.PlanQuery(header=h(1), observation=bag, seed=3,
                                                   n_samples=32)),
        Target(keys.posterior(robot), True, m.PosteriorQuery(header=h(), observation=bag,
                                                             seed=3, n_samples=32)),
        Target(keys.model(robot), True, m.ModelQuery(header=h())),
        Target(keys.served(robot, "plan"), False, m.ServedQuery(
            header=h(1), kind="plan", client="fuzz/f0", query=m.PlanQuery(
                header=h(1), observation=bag, seed=3), reply=m.PlanReply(
                header=h(1), action=first_act, remaining=m.Gain(0.5, 0.01)))),
    ]
    for service in services:
        out.append(Target(keys.status(robot, service), False, m.Status(
            header=h(), service=service, instance="fuzz", counters={"x": 1})))
    return [t for t in out if allowed is None or t.kind in allowed]


# -- mutations of the decoded tree ---------------------------------------------------------------

def _deep(depth: int, leaf) -> object:
    for _ in range(depth):
        leaf = {"a": leaf}
    return leaf


def _array(dtype: str, shape: list, data: bytes) -> dict:
    return {"dtype": dtype, "shape": shape, "data": data}


VALUES = {
    "nan": math.nan, "inf": math.inf, "-inf": -math.inf, "negative": -5,
    "most_negative": -2**63, "huge": 2**64 - 1, "zero": 0, "true": True, "none": None,
    "empty_str": "", "long_str": "x" * 70_000, "bad_chunk": "Bad Robot/*", "list": [1, 2, 3],
    "map": {"a": 1}, "bin": b"\x00" * 16, "deep_map": _deep(40, 1),
    "deep_list": [[[[[[[[[[[[[[[[[[[[0]]]]]]]]]]]]]]]]]]]],
    "array_huge_shape": _array("float64", [10**9], b""),
    "array_overflow_shape": _array("int64", [2**62, 2**62], b""),
    "array_negative_shape": _array("int64", [-1], b""),
    "array_bad_dtype": _array("object", [1], b"\x00" * 8),
    "array_short_data": _array("int64", [4], b"\x00" * 8),
    "array_nan": _array("float64", [3], np.array([math.nan, 0.5, 0.5]).tobytes()),
    "array_negative_counts": _array("int64", [3], np.array([-5, 1, 2]).tobytes()),
    "array_3d": _array("float64", [1, 1, 1], np.ones(1).tobytes()),
    "many_items": list(range(5000)),
}


def _nodes(tree, path=()) -> list[tuple]:
    """Every (container, key, path) below ``tree`` (map keys and list indices)."""
    out = []
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(
        tree, list) else ()
    for k, v in items:
        out.append((tree, k, (*path, k)))
        if isinstance(v, dict | list):
            out += _nodes(v, (*path, k))
    return out


def _mutate_tree(tree: dict, rng: np.random.Generator, other_types: list[str]) -> str:
    nodes = _nodes(tree)
    if not nodes:
        tree["header"] = None
        return "header none"
    parent, k, path = nodes[int(rng.integers(len(nodes)))]
    what = rng.random()
    header = tree.get("header")
    where = ".".join(map(str, path))
    if what < 0.08 and isinstance(parent, dict):
        del parent[k]
        return f"drop {where}"
    if what < 0.16 and isinstance(parent, dict):
        parent[f"unknown_{int(rng.integers(100))}"] = 1
        return f"unknown field beside {where}"
    if what < 0.20:
        tree["type"] = other_types[int(rng.integers(len(other_types)))]
        return "retag"
    if what < 0.24 and isinstance(header, dict):
        header["schema"] = int(rng.choice([0, 2, 99]))
        return "schema"
    if what < 0.28 and isinstance(header, dict):
        header["robot"] = "other_robot"
        return "robot"
    name = list(VALUES)[int(rng.integers(len(VALUES)))]
    parent[k] = copy.deepcopy(VALUES[name])  # a second mutation may change it in place
    return f"{name} at {where}"


def _mutate_bytes(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    b = bytearray(data)
    what = int(rng.integers(4))
    if what == 0:
        for _ in range(int(rng.integers(1, 8))):
            i = int(rng.integers(len(b)))
            b[i] = int(rng.integers(256))
        return bytes(b), "flip bytes"
    if what == 1:
        return bytes(b[: int(rng.integers(len(b)))]), "truncate"
    if what == 2:
        i = int(rng.integers(len(b)))
        return bytes(b[:i] + rng.bytes(int(rng.integers(1, 64))) + b[i:]), "insert bytes"
    i, j = sorted(int(x) for x in rng.integers(len(b), size=2))
    return bytes(b[:j] + b[i:j] + b[j:]), "splice"


_MANY_ENTRIES = msgpack.packb({str(i): i for i in range(5000)})
_OVER: dict[int, bytes] = {}


def _over(limit: int) -> bytes:
    """A map holding a bin of ``limit`` bytes: just over the key's limit."""
    if limit not in _OVER:
        _OVER[limit] = msgpack.packb({"type": "x", "pad": b"\x00" * limit})
    return _OVER[limit]


def _whole(target: Target, limit: int, others: list[Target],
           rng: np.random.Generator) -> tuple[bytes, str]:
    what = int(rng.integers(7))
    if what == 0:
        return NESTED, "nested map 10,000 deep"
    if what == 1:
        return rng.bytes(int(rng.integers(0, 512))), "random bytes"
    if what == 2:
        return b"", "empty"
    if what == 3:
        other = others[int(rng.integers(len(others)))]
        return encode(other.message), f"a {type(other.message).__name__} on this key"
    if what == 4:
        return _over(limit), "over the size limit"
    if what == 5:
        return b"\xdd\xff\xff\xff\xff", "array declaring 4 billion items"
    return _MANY_ENTRIES, "map of 5,000 entries"


def payloads(targets: list[Target], n: int, seed: int, limits: dict[str, int],
             valid_share: float = 0.1) -> Iterator[Payload]:
    """``n`` payloads: first the nested map and a valid message on every target, then seeded
    random mutations spread over the targets."""
    rng = np.random.default_rng(seed)
    trees = {t.key: msgpack.unpackb(encode(t.message)) for t in targets}
    type_tags = sorted({tree["type"] for tree in trees.values()} | {"plan_reply", "nonsense"})
    sent = 0
    for t in targets:
        for data, what in ((NESTED, "nested map 10,000 deep"), (encode(t.message), "valid")):
            if sent < n:
                sent += 1
                yield Payload(t, data, what)
    while sent < n:
        t = targets[int(rng.integers(len(targets)))]
        r = rng.random()
        if r < valid_share:
            data, what = encode(t.message), "valid"
        elif r < 0.55 + valid_share / 2:
            tree = msgpack.unpackb(encode(t.message))
            what = _mutate_tree(tree, rng, [x for x in type_tags if x != tree["type"]])
            if rng.random() < 0.25:
                what += ", " + _mutate_tree(tree, rng, type_tags)
            try:
                data = msgpack.packb(tree)
            except (OverflowError, TypeError, ValueError):
                data, what = _mutate_bytes(encode(t.message), rng)
        elif r < 0.8:
            data, what = _mutate_bytes(encode(t.message), rng)
        else:
            data, what = _whole(t, limits.get(t.kind, 65536), targets, rng)
        sent += 1
        yield Payload(t, data, what)
