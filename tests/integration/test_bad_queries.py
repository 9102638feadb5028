"""Malformed queries to live services over zenoh get an error reply naming the problem, and the
services keep serving; with no planner up a query fails within its timeout, clearly."""

from __future__ import annotations

import math
import time

import msgspec
import numpy as np
import pytest
from agent_fixtures import agent_sets, launch_agent
from bus_fixtures import bus_config

from shared.bus.base import QueryError
from shared.bus.service import request
from shared.bus.zbus import ZenohBus
from shared.contract import decode, encode, keys
from shared.contract import messages as m

pytestmark = pytest.mark.integration
ROBOT = "bad_bot"


@pytest.fixture(scope="module")
def bus(tmp_path_factory, model_dir, exp1_dir):
    with launch_agent(tmp_path_factory.mktemp("bad"), agent_sets(model_dir, exp1_dir),
                      ROBOT) as endpoint:
        with ZenohBus.open(bus_config(endpoint, ROBOT)) as b:
            yield b


def _good() -> dict:
    bag = np.zeros(25, np.int64)
    bag[[2, 7, 20]] = [5, 9, 30]
    q = m.PlanQuery(header=m.header(ROBOT, "test/bad"), observation={"v": bag}, seed=1)
    return msgspec.msgpack.decode(encode(q))


def _array(dtype: str, shape: list[int], data: bytes) -> dict:
    return {"dtype": dtype, "shape": shape, "data": data}


def _belief(posterior, particles) -> dict:
    p, k = np.asarray(posterior, np.float64), np.asarray(particles, np.float64)
    return {"observed": ["v"], "posterior": _array("float64", list(p.shape), p.tobytes()),
            "particles": _array("float64", list(k.shape), k.tobytes())}


def _with(**changes) -> bytes:
    raw = _good()
    for k, v in changes.items():
        if v is None:
            raw.pop(k, None)
        else:
            raw[k] = v
    return msgspec.msgpack.encode(raw)


UNIFORM = np.full(8, 1 / 8)
CASES = [
    ("wrong type", _with(seed="zero"), "seed", "bad_request"),
    ("wrong type in array", _with(observation={"v": [1, 2, 3]}), "observation.v",
     "bad_request"),
    ("float counts", _with(observation={"v": _array("float64", [25], np.ones(25).tobytes())}),
     "observation.v", "bad_request"),
    ("unknown action", _with(candidates=["fly"]), "candidates[0]", "unknown_name"),
    ("unknown modality", _with(observation={"smell": _array("int64", [3], bytes(24))}),
     "observation.smell", "unknown_name"),
    ("wrong vocabulary", _with(observation={"v": _array("int64", [24], bytes(192))}),
     "observation.v", "bad_request"),
    ("NaN in a belief", _with(observation=None, belief=_belief(
        [math.nan] + [1 / 7] * 7, np.tile(UNIFORM, (4, 1)))), "belief.posterior", "bad_request"),
    ("unnormalised belief", _with(observation=None, belief=_belief(
        np.full(8, 0.5), np.tile(UNIFORM, (4, 1)))), "belief.posterior", "bad_request"),
    ("oversized array", _with(observation={"v": _array("int64", [10**9], b"")}),
     "observation.v", "too_large"),
    ("oversized belief", _with(observation=None, belief=_belief(
        UNIFORM, np.tile(UNIFORM, (30_000, 1)))), "belief.particles", "too_large"),
    ("too many samples", _with(n_samples=10**8), "n_samples", "too_large"),
    ("unknown policy", _with(policy="psychic"), "policy", "unknown_name"),
    ("garbage bytes", b"\xc1\xff\x00garbage", "", "bad_request"),
    ("not a map", msgspec.msgpack.encode([1, 2, 3]), "", "bad_request"),
    ("another message type", encode(m.ModelQuery(header=m.header(ROBOT, "test/bad"))), "type",
     "bad_request"),
    ("unknown field", _with(seeed=1), "seeed", "bad_request"),
    ("unknown header field", _with(header={**_good()["header"], "priority": 1}),
     "header.priority", "bad_request"),
    ("newer schema", _with(header={**_good()["header"], "schema": m.SCHEMA_VERSION + 1}),
     "header.schema", "unsupported_schema"),
    ("another robot", _with(header={**_good()["header"], "robot": "other_bot"}),
     "header.robot", "wrong_robot"),
    ("nested 10,000 deep", b"\x81\xa1a" * 10000 + b"\xc0", "", "too_large"),
    ("over the key's size limit", _with(observation={"v": _array("int64", [2**20],
                                                                 bytes(2**23))}),
     "", "too_large"),
]


@pytest.mark.parametrize("what, payload, field, code", CASES, ids=[c[0] for c in CASES])
def test_bad_plan_query_gets_error_reply_and_planner_keeps_serving(bus, what, payload, field,
                                                                    code):
    t0 = time.monotonic()
    replies = bus.query(keys.plan(ROBOT), payload, 10.0)
    assert time.monotonic() - t0 < 5
    reply = decode(replies[0], m.PlanReply)
    assert reply.error is not None, what
    assert (reply.error.field, reply.error.code) == (field, code), reply.error
    assert reply.error.message
    ok = decode(bus.query(keys.plan(ROBOT), _with(), 10.0)[0], m.PlanReply)
    assert ok.error is None and ok.action in {"grasp", "hit", "shake"}


def _inference_status(bus) -> m.Status:
    got: list[bytes] = []
    sub = bus.subscribe(keys.status(ROBOT, "inference"), lambda k, p: got.append(p))
    deadline = time.monotonic() + 10
    while not got:
        assert time.monotonic() < deadline, "no status from inference"
        time.sleep(0.02)
    sub.undeclare()
    return decode(got[0], m.Status)


def test_bad_posterior_query_and_model_mismatch(bus):
    q = msgspec.msgpack.decode(encode(m.PosteriorQuery(header=m.header(ROBOT, "t/b"))))
    q["observation"] = {"h": _array("int64", [99], bytes(99 * 8))}
    reply = decode(bus.query(keys.posterior(ROBOT), msgspec.msgpack.encode(q), 10)[0],
                   m.PosteriorReply)
    assert reply.error.field == "observation.h" and "vocabulary" in reply.error.message
    failed = _inference_status(bus).counters.get("queries_failed", 0)
    q["observation"] = {"v": _array("int64", [25], np.ones(25, np.int64).tobytes())}
    q["n_samples"] = -5
    reply = decode(bus.query(keys.posterior(ROBOT), msgspec.msgpack.encode(q), 10)[0],
                   m.PosteriorReply)
    assert (reply.error.field, reply.error.code) == ("n_samples", "bad_request")
    assert "-5" in reply.error.message
    # Refused by the contract, not failed inside the service (which would log a traceback).
    counters = _inference_status(bus).counters
    assert counters.get("queries_failed", 0) == failed
    assert counters["queries_rejected.bad_request"] >= 2
    with pytest.raises(QueryError, match="model_mismatch"):
        request(bus, keys.model(ROBOT), m.ModelQuery(header=m.header(ROBOT, "t/b"),
                                                     model_id="000000000000"), m.ModelReply, 10)
    assert request(bus, keys.model(ROBOT), m.ModelQuery(header=m.header(ROBOT, "t/b")),
                   m.ModelReply, 10).model_id


def test_no_planner_fails_within_timeout_with_clear_message(bus):
    t0 = time.monotonic()
    with pytest.raises(QueryError) as err:
        request(bus, keys.plan("nobody_home"), m.PlanQuery(
            header=m.header("nobody_home", "t/b"), observation={"v": np.ones(25, np.int64)}),
            m.PlanReply, 2.0)
    assert time.monotonic() - t0 < 2.5
    assert "no queryable answered" in str(err.value) or "timeout" in str(err.value)
    assert "plan" in str(err.value)
