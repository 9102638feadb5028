"""Action helpers of the contract: action durations are announced or the paper's, never guessed."""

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
