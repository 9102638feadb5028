"""Action helpers of the contract: initial actions and durations are announced or the
paper's, never guessed."""

from __future__ import annotations

import pytest

from shared.contract import ContractError
from shared.contract.actions import durations_by_modality


def test_durations_announced_override_the_paper_defaults():
    am = {"look": "v", "grasp": "h"}
    assert durations_by_modality(am, {"look": 0.5}) == {"v": 0.5, "h": 3.0}


def test_unknown_action_duration_is_none_or_an_error_naming_the_action():
    am = {"look": "v", "m07": "m07"}
    assert durations_by_modality(am, None) is None
    with pytest.raises(ContractError, match="m07") as e:
        durations_by_modality(am, {}, required=True)
    assert e.value.field == "action_duration"
    assert durations_by_modality(am, {"m07": 0.25}) == {"v": 2.0, "m07": 0.25}


def test_initial_modalities_name_an_unknown_action():
    from shared.contract.actions import action_map, initial_modalities

    am = action_map(("v", "h", "ah", "as"))
    assert initial_modalities(am, ["look", "hit"]) == ("v", "ah")
    with pytest.raises(ContractError, match="'sniff'") as e:
        initial_modalities(am, ["look", "sniff"])
    assert (e.value.field, e.value.code) == ("initial[1]", "unknown_name")


def test_cost_aware_plan_query_without_known_durations_names_the_problem():
    import numpy as np

    from services.nodes.planner.logic import answer
    from shared.contract import messages as m
    from shared.contract.actions import action_map
    from shared.model.agent import PlannerSettings
    from shared.model.params import ModelParams

    p = ModelParams(modalities=("m1", "m2"), phi=(np.full((3, 4), 0.25), np.full((3, 2), 0.5)),
                    beta=np.array([0.45, 0.45, 0.1]), lam=2.0, weights=np.array([8.0, 4.0]),
                    n_features=np.array([8, 4]))
    am = action_map(p.modalities)
    q = m.PlanQuery(header=m.header("r1", "t/q"), observation={"m1": np.ones(4, np.int64)},
                    policy="cost_aware", n_samples=4)
    with pytest.raises(ContractError, match="cost_aware needs every action's duration") as e:
        answer(p, q, PlannerSettings(), am, None)
    assert (e.value.field, e.value.code) == ("policy", "missing")
