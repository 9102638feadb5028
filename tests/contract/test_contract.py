"""The message contract: roundtrips, the plain-msgpack wire schema, rejection of bad input."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from contract_samples import equal, samples

from shared.contract import ContractError, Known, codec, decode, decode_any, encode
from shared.contract import messages as m


@pytest.mark.parametrize("name", list(samples()))
def test_roundtrip_every_message(name):
    msg = samples()[name]
    data = encode(msg)
    back = decode(data, type(msg))
    assert equal(back, msg)
    assert equal(decode_any(data), msg)


def test_every_message_type_has_a_sample():
    assert set(samples()) == set(m.MESSAGE_TYPES)


def test_wire_is_plain_msgpack_with_documented_arrays():
    msg = samples()["Features"]
    raw = msgpack.unpackb(encode(msg))
    assert raw["type"] == "features"
    assert raw["header"]["robot"] == "test_bot" and raw["header"]["seq"] == 7
    arr = raw["counts"]
    assert arr["dtype"] == "int64" and arr["shape"] == [4]
    assert np.frombuffer(arr["data"], "<i8").tolist() == [0, 3, 1, 0]


def test_plain_msgpack_client_can_build_a_query():
    # What a client in any language does: a map with the documented fields.
    obs = np.array([1, 0, 2, 0], "<i8")
    data = msgpack.packb({
        "type": "plan_query",
        "header": {"schema": 1, "robot": "r1", "episode": 0, "step": 0, "seq": 0,
                   "stamp_ns": 0, "source": "client"},
        "observation": {"v": {"dtype": "int64", "shape": [4], "data": obs.tobytes()}},
        "policy": "greedy"})
    q = decode(data, m.PlanQuery)
    assert q.observation["v"].tolist() == [1, 0, 2, 0] and q.candidates is None


def _wire(name):
    return msgpack.unpackb(encode(samples()[name]))


def _reject(data: dict | bytes, cls, field: str, words: str, known=None, code="bad_request"):
    payload = data if isinstance(data, bytes) else msgpack.packb(data)
    with pytest.raises(ContractError) as info:
        decode(payload, cls, known)
    assert info.value.field == field, str(info.value)
    assert words in str(info.value)
    assert info.value.code == code
    return info.value


def test_rejects_wrong_types():
    d = _wire("Decision")
    d["header"]["step"] = "two"
    _reject(d, m.Decision, "header.step", "Expected `int`, got `str`")
    d = _wire("Decision")
    d["gains"]["grasp"] = [0.1]
    _reject(d, m.Decision, "gains.grasp", "Expected `array` of at least length 2")
    d = _wire("EpisodeEvent")
    d["event"] = "restart"
    _reject(d, m.EpisodeEvent, "event", "restart")
    d = _wire("EpisodeEvent")
    d["action_duration"]["look"] = 0.0
    _reject(d, m.EpisodeEvent, "action_duration.look", "must be > 0 seconds")
    d = _wire("EpisodeEvent")
    d["action_duration"]["sniff"] = 1.0
    _reject(d, m.EpisodeEvent, "action_duration.sniff", "not an action", code="unknown_name")
    d = _wire("EpisodeEvent")
    d["initial"] = ["look", "sniff"]
    _reject(d, m.EpisodeEvent, "initial[1]", "'sniff' is not an action", code="unknown_name")


def test_rejects_nan_and_unnormalised_probabilities():
    d = _wire("BeliefMsg")
    d["belief"]["posterior"]["data"] = np.array([np.nan, 0.5, 0.5]).tobytes()
    _reject(d, m.BeliefMsg, "belief.posterior", "NaN")
    d["belief"]["posterior"]["data"] = np.array([0.5, 0.5, 0.5]).tobytes()
    _reject(d, m.BeliefMsg, "belief.posterior", "not normalised")
    d = _wire("BeliefMsg")
    d["model_id"] = ""  # a belief of no known model: a planner could not tell it is its own
    _reject(d, m.BeliefMsg, "model_id", "non-empty string")
    d = _wire("Decision")
    d["remaining"] = [float("nan"), 0.0]
    _reject(d, m.Decision, "remaining.value", "NaN")
    d = _wire("ModelReply")
    d["phi"][1]["data"] = np.full((3, 2), 0.7).tobytes()
    _reject(d, m.ModelReply, "phi[1]", "not normalised")


def test_rejects_bad_arrays():
    d = _wire("Features")
    d["counts"]["dtype"] = "object"
    _reject(d, m.Features, "counts", "dtype 'object' is not allowed")
    d = _wire("Features")
    d["counts"]["shape"] = [5]
    _reject(d, m.Features, "counts", "needs 40")
    d = _wire("Features")
    d["counts"] = {"dtype": "int64", "shape": [2**40], "data": b""}
    _reject(d, m.Features, "counts", "exceeds", code="too_large")
    d = _wire("Features")
    d["counts"]["data"] = np.array([0, -3, 1, 0]).tobytes()
    _reject(d, m.Features, "counts", "negative counts")
    d = _wire("Features")
    d["counts"] = {"dtype": "float64", "shape": [4], "data": np.zeros(4).tobytes()}
    _reject(d, m.Features, "counts", "must be integers")


def test_rejects_garbage_and_oversized_messages():
    _reject(b"\xc1\x00garbage", m.PlanQuery, "", "not a valid msgpack")
    _reject(b"\x07", m.PlanQuery, "", "not a PlanQuery message")
    _reject(_wire("PlanReply"), m.PlanQuery, "type", "is not PlanQuery")
    with pytest.raises(ContractError) as info:
        decode(b"\x00" * (codec.MAX_MESSAGE_BYTES + 1), m.PlanQuery)
    assert info.value.code == "too_large"
    with pytest.raises(ContractError):
        decode("not bytes", m.PlanQuery)


def test_rejects_inconsistent_query():
    d = _wire("PlanQuery")
    del d["observation"]
    _reject(d, m.PlanQuery, "observation", "exactly one of observation or belief")
    d = _wire("PlanReply")
    del d["remaining"]
    _reject(d, m.PlanReply, "remaining", "required")


def test_unknown_actions_and_modalities_against_the_world_and_model():
    known = Known(actions={"look", "grasp", "hit", "shake"}, modalities={"v", "h", "ah", "as"},
                  vocab={"v": 4}, n_columns=3)
    q = samples()["PlanQuery"]
    assert decode(encode(q), m.PlanQuery, known).candidates == ["grasp"]
    d = _wire("PlanQuery")
    d["candidates"] = ["grasp", "fly"]
    _reject(d, m.PlanQuery, "candidates[1]", "unknown action 'fly'", known, "unknown_name")
    d = _wire("PlanQuery")
    d["observation"]["x"] = d["observation"]["v"]
    _reject(d, m.PlanQuery, "observation.x", "unknown modality 'x'", known, "unknown_name")
    d = _wire("PlanQuery")
    d["observation"]["v"] = {"dtype": "int64", "shape": [2], "data": bytes(16)}
    _reject(d, m.PlanQuery, "observation.v", "vocabulary has 4", known)
    _reject(_wire("Decision") | {"action": "fly"}, m.Decision, "action", "unknown action",
            known, "unknown_name")


def test_construction_validates_too():
    with pytest.raises(ContractError, match="posterior"):
        m.BeliefState(observed=[], posterior=np.array([0.9, 0.3]), particles=np.eye(2))
    with pytest.raises(ContractError, match="robot"):
        m.header("Bad Robot", "x")


@pytest.mark.parametrize("name", list(samples()))
def test_unknown_fields_are_refused_by_name_at_every_level(name):
    d = _wire(name)
    d["added_in_a_later_revision"] = 1
    _reject(d, m.MESSAGE_TYPES[name], "added_in_a_later_revision", "unknown field")
    d = _wire(name)
    d["header"]["priority"] = "urgent"
    _reject(d, m.MESSAGE_TYPES[name], "header.priority", "unknown field")


def test_unknown_fields_inside_nested_structs_are_refused():
    d = _wire("BeliefMsg")
    d["belief"]["temperature"] = 0.5
    _reject(d, m.BeliefMsg, "belief.temperature", "unknown field 'temperature'")
    d = _wire("Decision")
    action = next(iter(d["gains"]))
    d["gains"][action].append(0.0)  # [value, stderr] and one more
    _reject(d, m.Decision, f"gains.{action}", "length 2")
    d = _wire("PlanReply")
    d["error"] = {"code": "internal", "message": "x", "trace": "..."}
    _reject(d, m.PlanReply, "error.trace", "unknown field")


def test_a_schema_newer_than_ours_is_refused_by_name():
    for name in ("Status", "PlanQuery", "BeliefMsg"):
        d = _wire(name)
        d["header"]["schema"] = m.SCHEMA_VERSION + 1
        _reject(d, m.MESSAGE_TYPES[name], "header.schema", "newer than this side speaks",
                code="unsupported_schema")
    d = _wire("Status")
    d["header"]["schema"] = m.SCHEMA_VERSION
    assert decode(msgpack.packb(d), m.Status).header.schema == m.SCHEMA_VERSION


def test_encode_refuses_unsupported_dtypes():
    msg = samples()["RawSensing"]
    msg.data["bad"] = np.array(["a"])
    with pytest.raises(ContractError, match="not allowed"):
        encode(msg)


def test_model_params_and_belief_travel_through_the_contract():
    from shared.contract.convert import belief_state, model_params, model_reply, to_belief
    from shared.model import params as params_mod

    p = params_mod.ModelParams(modalities=("v", "h"),
                               phi=(np.full((3, 4), 0.25), np.full((3, 2), 0.5)),
                               beta=np.array([0.45, 0.45, 0.1]), lam=2.0,
                               weights=np.array([100.0, 50.0]), n_features=np.array([100, 50]))
    reply = decode(encode(model_reply(m.header("r1", "inference/p0"), p, {"look": "v"})),
                   m.ModelReply)
    back = model_params(reply)
    assert back.model_id == p.model_id and back.modalities == p.modalities
    assert all(np.array_equal(a, b) for a, b in zip(back.phi, p.phi, strict=True))
    assert reply.action_modality == {"look": "v"}
    b = params_mod.Belief(posterior=np.array([0.7, 0.3]),
                          particles=np.array([[0.6, 0.4], [0.8, 0.2]]), observed=("v",))
    state = decode(encode(m.BeliefMsg(header=m.header("r1", "x"), model_id=p.model_id,
                                      belief=belief_state(b))), m.BeliefMsg).belief
    assert to_belief(state).observed == ("v",)
    assert np.array_equal(to_belief(state).particles, b.particles)


def test_integers_fit_int64_and_names_in_keys_are_key_chunks():
    d = _wire("Features")
    d["header"]["episode"] = 2**64 - 1  # valid msgpack, but no int64 (numpy, rerun) holds it
    _reject(d, m.Features, "header.episode", "64-bit", code="too_large")
    for field, value, words in (("modality", "x" * 70_000, "longer than 64"),
                                ("action", "Look Around", "snake_case")):
        d = _wire("Features")
        d[field] = value  # it would name the key features/<modality>: zenoh cannot send that
        _reject(d, m.Features, field, words)
        d = _wire("RawSensing")
        d[field] = value
        _reject(d, m.RawSensing, field, words)


def test_an_action_lasts_at_most_an_hour():
    d = _wire("RawSensing")
    d["duration_s"] = 1e300  # finite, but a viewer's clock summing it would overflow
    _reject(d, m.RawSensing, "duration_s", "<= 3600")
    d = _wire("EpisodeEvent")
    d["action_duration"]["look"] = 1e9
    _reject(d, m.EpisodeEvent, "action_duration.look", "<= 3600")
