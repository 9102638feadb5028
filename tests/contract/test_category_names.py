"""Category names: from train.json, validated wherever they travel; empty observations are
refused by name."""

from __future__ import annotations

import numpy as np
import pytest
from contract_samples import samples

from shared.agentconfig import ModelConfig, category_names
from shared.contract import ContractError, decode, encode
from shared.contract import messages as m


def test_names_from_training_metadata(tmp_path):
    meta = {"category_groups": {"0": 2, "1": 1, "2": 2}, "group_names": {"1": "cup",
                                                                         "2": "bell"}}
    assert category_names(meta, 3) == ["c0 bell", "c1 cup", "c2 bell", "new"]
    assert category_names({"category_groups": {0: 1}}, 1) == ["c0 group 1", "new"]  # no names
    assert category_names({"category_groups": {0: 0}}, 1) == ["c0", "new"]  # no labels
    assert category_names({}, 2) == ["c0", "c1", "new"]
    given = {"category_names": ["a", "b", "new"], **meta}
    assert category_names(given, 2) == ["a", "b", "new"]
    assert category_names(given, 3) == ["c0 bell", "c1 cup", "c2 bell", "new"]  # stale list
    (tmp_path / "train.json").write_text('{"category_groups": {"0": 1}, '
                                         '"group_names": {"1": "cup"}}')
    assert ModelConfig(dir=str(tmp_path)).category_names(1) == ["c0 cup", "new"]
    assert ModelConfig(dir=str(tmp_path / "none")).category_names(1) == ["c0", "new"]
    (tmp_path / "train.json").write_text("{not json")
    with pytest.raises(ValueError, match="unreadable"):
        ModelConfig(dir=str(tmp_path)).category_names(1)


def test_names_travel_in_beliefs_replies_and_model():
    s = samples()
    b = s["BeliefMsg"]
    named = m.BeliefMsg(header=b.header, belief=b.belief, model_id="x",
                        categories=["c0 cup", "c1 bell", "new"])
    assert decode(encode(named), m.BeliefMsg).categories == ["c0 cup", "c1 bell", "new"]
    with pytest.raises(ContractError, match="2 names for 3 categories") as e:
        m.BeliefMsg(header=b.header, belief=b.belief, model_id="x", categories=["a", "b"])
    assert e.value.field == "categories"
    with pytest.raises(ContractError, match="twice"):
        m.PosteriorReply(header=b.header, belief=b.belief, categories=["a", "a", "b"])
    r = s["ModelReply"]
    with pytest.raises(ContractError) as e:
        m.ModelReply(header=r.header, model_id="m", modalities=r.modalities, phi=r.phi,
                     beta=r.beta, lam=1.0, weights=r.weights, n_features=r.n_features,
                     vocab={"v": 5})
    assert e.value.field == "vocab.v"
    reply = m.PlanReply(header=b.header, action="hit", remaining=m.Gain(0.1, 0.0),
                        posterior=np.array([0.2, 0.8]), categories=["c0", "new"],
                        category="new")
    assert decode(encode(reply), m.PlanReply).posterior.tolist() == [0.2, 0.8]


@pytest.mark.parametrize("cls", [m.PlanQuery, m.PosteriorQuery])
def test_an_empty_observation_is_refused(cls):
    with pytest.raises(ContractError, match="is empty") as e:
        cls(header=m.header("r", "t/x"), observation={})
    assert e.value.field == "observation"
