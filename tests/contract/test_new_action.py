"""A fifth sensing action is one registry entry: the dataset world offers it, training fits its
modality, an episode in process and the sim driver on the bus perform it."""

from __future__ import annotations

import numpy as np
import pytest

from shared.agentconfig import WorldConfig
from shared.contract import actions as registry

PAPER = {"v", "as", "ah", "h"}


@pytest.fixture
def weigh():
    """The dummy action "weigh" (modality "wt", 0.5 s), removed from the table afterwards."""
    entry = registry.register_action("weigh", "wt", 0.5, 25)
    yield entry
    del registry._ACTIONS["weigh"]   # the table has no public removal; tests restore it


@pytest.fixture
def five_modality_data(tmp_path):
    """Six kinds of object, two of each: vision tells two halves apart, weighing tells every
    kind apart, haptics and both sounds tell nothing (the same words for every object)."""
    from shared.data.dataset import write_dataset

    rng = np.random.default_rng(3)
    kinds = np.repeat(np.arange(6), 2)

    def draw():
        bags = {m: rng.multinomial(100, np.full(5, 0.2), size=len(kinds)) for m in ("h", "ah",
                                                                                   "as")}
        bags["v"] = np.stack([rng.multinomial(100, [0.7, 0.1, 0.1, 0.1] if k < 3 else
                                              [0.1, 0.1, 0.1, 0.7]) for k in kinds])
        bags["wt"] = np.stack([rng.multinomial(100, np.where(np.arange(6) == k, 0.75, 0.05))
                               for k in kinds])
        return bags

    return write_dataset(tmp_path / "data", draw(), draw(), kinds + 1)


def test_the_table_holds_the_paper_actions():
    assert {a: (e.modality, e.duration_s, e.codebook_size)
            for a, e in registry.ACTIONS.items()} == {
        "look": ("v", 2.0, 25), "grasp": ("h", 3.0, 5), "hit": ("ah", 1.5, 25),
        "shake": ("as", 4.0, 25)}
    assert registry.action_map(("v", "as")) == {"look": "v", "shake": "as"}
    assert registry.codebook_sizes(("h", "v")) == {"h": 5, "v": 25}


@pytest.mark.parametrize("args, field", [
    (("look", "x", 1.0, 3), "action"),           # taken action
    (("peek", "v", 1.0, 3), "modality"),         # modality sensed by look already
    (("Peek", "x", 1.0, 3), "action"),           # not a key chunk
    (("peek", "x/y", 1.0, 3), "modality"),
    (("peek", "x", 0.0, 3), "duration_s"),
    (("peek", "x", float("nan"), 3), "duration_s"),
    (("peek", "x", 1.0, 0), "codebook_size"),
    (("peek", "x", 1.0, 2.5), "codebook_size"),
])
def test_a_bad_entry_is_refused_naming_the_field(args, field):
    from shared.contract import ContractError

    with pytest.raises(ContractError) as e:
        registry.register_action(*args)
    assert field in str(e.value)
    assert "peek" not in registry.ACTIONS


def test_registry_derivations_follow_a_new_entry(weigh):
    from shared.contract import ContractError
    from shared.features import describe, register_descriptor

    assert registry.action_map(("v", "wt")) == {"look": "v", "weigh": "wt"}
    assert registry.durations_by_modality({"weigh": "wt"}, None) == {"wt": 0.5}
    assert registry.codebook_sizes(["wt"]) == {"wt": 25}
    with pytest.raises(ContractError, match="'smell'"):
        registry.codebook_sizes(["smell"])
    register_descriptor("wt", lambda data: np.asarray(data["grams"], float).reshape(-1, 1))
    try:
        assert describe("wt", {"grams": [3.0, 4.0]}).tolist() == [[3.0], [4.0]]
    finally:
        from shared.features.codebooks import DESCRIPTORS
        del DESCRIPTORS["wt"]


def test_a_fifth_action_runs_through_training_and_an_episode(weigh, five_modality_data,
                                                            tmp_path):
    from shared.contract.actions import durations_by_modality, initial_modalities
    from shared.model.episode import run_episode
    from shared.model.params import ModelParams
    from sim.training import train
    from sim.worlds import episode_seed, make_world

    cfg = WorldConfig(kind="dataset", data=str(five_modality_data))
    meta = train(tmp_path / "model", cfg, seed=1, iters=40, chains=1, progress=False)
    assert meta["modalities"] == ["v", "as", "ah", "h", "wt"]
    params = ModelParams.load(tmp_path / "model" / "params.npz")
    w = make_world(cfg).world
    assert w.actions == ("look", "shake", "hit", "grasp", "weigh")
    assert w.action_duration["weigh"] == 0.5
    am = w.action_modality
    mod_act = {mod: a for a, mod in am.items()}
    durations = durations_by_modality(am, w.action_duration, required=True)
    for oid in ("object01", "object06"):
        s = episode_seed(4, 1, oid)

        def observe(mod, oid=oid, s=s):
            return w.perform(oid, mod_act[mod], np.random.default_rng(s)).data["counts"]

        tr = run_episode(params, observe, initial_modalities(am, ["look"]), seed=s,
                         n_samples=200, durations=durations)
        gains = {m: g.value for m, g in tr.steps[0].gains.items()}
        assert set(gains) == {"as", "ah", "h", "wt"}
        assert tr.steps[0].modality == "wt"                 # the only telling action
        assert gains["wt"] > 3 * max(gains[m] for m in ("as", "ah", "h"))
        tr = run_episode(params, observe, initial_modalities(am, ["weigh"]), seed=s,
                         n_samples=200, durations=durations, policy="cost_aware")
        assert tr.initial == ("wt",) and tr.initial_posterior.max() > 0.9


def test_the_sim_driver_performs_and_announces_a_fifth_action(weigh, five_modality_data):
    from services.nodes.features.service import FeatureService
    from services.nodes.simdriver.service import SimDriver
    from shared.agentconfig import AgentConfig
    from shared.bus.memory import MemoryBus
    from shared.config import load_config
    from shared.contract import decode, keys
    from shared.contract import messages as m

    robot = "unit_bot"
    bus = MemoryBus()
    sets = [f"bus.robot={robot}", f"world.data={five_modality_data}",
            'episode.objects=["object02"]', 'episode.initial=["weigh"]', "episode.wait_for=[]"]
    services = []
    for cls in (FeatureService, SimDriver):
        s = cls(load_config(AgentConfig, None, sets), bus)
        s.setup()
        services.append(s)
    features, driver = services
    driver.tick()
    while features.process():
        pass
    (start,) = [decode(p, m.EpisodeEvent) for k, p in bus.published
                if keys.parse(k).kind == "episode"]
    assert start.action_modality["weigh"] == "wt" and start.action_duration["weigh"] == 0.5
    assert start.initial == ["weigh"]
    raws = [decode(p, m.RawSensing) for k, p in bus.published if keys.parse(k).kind == "raw"]
    assert [(r.action, r.modality, r.duration_s) for r in raws] == [("weigh", "wt", 0.5)]
    (bag,) = [decode(p, m.Features) for k, p in bus.published
              if k == keys.features(robot, "wt")]
    assert bag.counts.tolist() == raws[0].data["counts"].tolist()
    assert bag.counts.sum() == 100
