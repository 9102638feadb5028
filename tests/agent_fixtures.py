"""Agent fixtures: a small MHDP trained on the paper's data (seconds), and the in-process
reference episodes the distributed agent must reproduce."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.agentconfig import AgentConfig, WorldConfig
from shared.model.episode import run_episode
from shared.model.params import ModelParams

N_SAMPLES = 300  # posterior samples in tests (fast, still a stable IG ranking)


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory, exp1_dir) -> Path:
    from services.cli.train import train

    out = tmp_path_factory.mktemp("model")
    train(out, WorldConfig(kind="dataset", data=str(exp1_dir)), seed=0, iters=60, chains=1,
          progress=False)
    return out


def agent_sets(model_dir: Path, exp1_dir: Path, objects=("object02", "object09"),
               seed: int = 7, policy: str = "greedy") -> list[str]:
    """--set overrides of a test deployment (dataset world, small sample counts)."""
    return [f"model.dir={model_dir}", f"world.data={exp1_dir}",
            f'episode.objects={list(objects)!r}'.replace("'", '"'), f"episode.seed={seed}",
            f"inference.n_samples={N_SAMPLES}", f"planner.n_samples={N_SAMPLES}",
            f'planner.policy="{policy}"']


def reference_decisions(model_dir: Path, exp1_dir: Path, objects, seed: int,
                        policy: str = "greedy") -> list[dict]:
    """run_episode (no bus) for each episode the sim driver would run: the actions chosen,
    the gains and the stop reason."""
    from services.simdriver.worlds import episode_seed, make_world

    cfg = AgentConfig()
    params = ModelParams.load(Path(model_dir) / "params.npz")
    lw = make_world(WorldConfig(kind="dataset", data=str(exp1_dir)))
    w = lw.world
    mod_act = {mod: a for a, mod in w.action_modality.items()}
    out = []
    for i, oid in enumerate(objects, start=1):
        s = episode_seed(seed, i, oid)

        def observe(mod, oid=oid, s=s):
            return w.perform(oid, mod_act[mod], np.random.default_rng(s)).data["counts"]

        tr = run_episode(params, observe, [w.action_modality[a] for a in cfg.episode.initial],
                         policy=policy, seed=s, n_samples=N_SAMPLES,
                         durations={mod: w.action_duration[a] for a, mod in
                                    w.action_modality.items()},
                         recognize_kwargs={"n_burnin": cfg.inference.n_burnin})
        out.append({"object_id": oid, "actions": [mod_act[st.modality] for st in tr.steps],
                    "gains": [{mod_act[k]: g.value for k, g in st.gains.items()}
                              for st in tr.steps], "stopped": tr.stopped,
                    "posterior": tr.steps[-1].posterior if tr.steps else tr.initial_posterior})
    return out
