"""Pure per-episode accumulation of bags and the recognition schedule of the inference service.

Step 0 is recognised once every initial modality has arrived; every later step as soon as its
one bag arrives. A bag that arrives again (a re-sent observation, two feature instances) is
ignored. An episode joined at a resume of step ``catch_up`` recognises only that step, once
every bag of steps 0..catch_up has arrived (the earlier beliefs are already out).
Recognition is ``shared.model.planner.recognize_step`` with the episode's seed and the step,
exactly as ``run_episode`` does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared.model.planner import recognize_step


@dataclass
class EpisodeBags:
    episode: int
    seed: int
    object_id: str
    initial: tuple[str, ...]  # modalities observed at step 0
    observation: dict[str, np.ndarray] = field(default_factory=dict)
    steps: dict[int, set[str]] = field(default_factory=dict)  # step -> modalities that arrived
    recognised: int = -1  # last recognised step
    belief: object = None
    catch_up: int = 0  # steps before it are not recognised on their own

    def add(self, step: int, modality: str, counts: np.ndarray) -> list[int]:
        """Record a bag; returns the steps that are now complete and due for recognition."""
        if step <= self.recognised or modality in self.observation:
            return []  # a duplicate (e.g. two feature instances)
        self.observation[modality] = counts
        self.steps.setdefault(step, set()).add(modality)
        due = []
        s = self.recognised + 1
        while s in self.steps and (s > 0 or set(self.initial) <= self.steps[0]):
            due.append(s)
            s += 1
        if due and due[-1] < self.catch_up:
            return []
        return [s for s in due if s >= self.catch_up]

    def observation_at(self, step: int) -> dict[str, np.ndarray]:
        mods = set().union(*(v for k, v in self.steps.items() if k <= step))
        return {m: c for m, c in self.observation.items() if m in mods}


def recognise_due(params, bags: EpisodeBags, due: list[int], n_samples: int,
                  recognize_kwargs: dict) -> list[tuple[int, object]]:
    """Recognise each due step in order; (step, Belief) pairs."""
    out = []
    for step in due:
        belief = recognize_step(params, bags.observation_at(step), bags.seed, step, n_samples,
                                recognize_kwargs=recognize_kwargs)
        bags.recognised, bags.belief = step, belief
        out.append((step, belief))
    return out
