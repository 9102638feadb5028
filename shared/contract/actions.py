"""Actions and the modalities they sense, as agreed between worlds and agent services.

``PAPER_ACTION_MODALITY`` and ``DEFAULT_DURATIONS`` are the paper's actions (look -> v,
grasp -> h, hit -> ah, shake -> as) and their default durations in simulated seconds.
``action_map`` and ``durations_by_modality`` turn what an ``EpisodeEvent`` announces into the
per-model maps every service uses, so inference, planner and replay agree on them.
"""

from __future__ import annotations

from shared.contract.errors import ContractError

#: The paper's actions and the modality (file suffix) each one reveals.
PAPER_ACTION_MODALITY: dict[str, str] = {"look": "v", "grasp": "h", "hit": "ah", "shake": "as"}
#: Default action durations in simulated seconds (the planner's action cost).
DEFAULT_DURATIONS: dict[str, float] = {"look": 2.0, "grasp": 3.0, "hit": 1.5, "shake": 4.0}


def action_map(modalities, given: dict[str, str] | None = None) -> dict[str, str]:
    """action -> modality for a model: the world's map if given, else the paper's names when
    every modality is one of the paper's, else each action named after its modality."""
    mods = tuple(modalities)
    if given:
        out = {a: mod for a, mod in given.items() if mod in mods}
        if set(out.values()) == set(mods):
            return out
    paper = {mod: a for a, mod in PAPER_ACTION_MODALITY.items()}
    if all(mod in paper for mod in mods):
        return {paper[mod]: mod for mod in mods}
    return {mod: mod for mod in mods}


def initial_modalities(action_modality: dict[str, str], initial) -> tuple[str, ...]:
    """The modalities an episode's initial actions sense (ContractError naming initial[i] for
    an action the map does not know)."""
    for i, a in enumerate(initial):
        if a not in action_modality:
            raise ContractError(f"initial[{i}]", f"action {a!r} senses no modality of the "
                                f"model (known actions: {', '.join(action_modality)})",
                                "unknown_name")
    return tuple(action_modality[a] for a in initial)


def durations_by_modality(action_modality: dict[str, str],
                          action_duration: dict[str, float] | None,
                          required: bool = False) -> dict[str, float] | None:
    """Seconds per modality: each action's announced duration, else the paper's default for a
    paper action. When some action has neither: a ContractError naming it if `required`
    (cost-aware planning, a time budget), else None (planning without durations)."""
    src = action_duration or {}
    missing = [a for a in action_modality if a not in src and a not in DEFAULT_DURATIONS]
    if missing:
        if required:
            raise ContractError("action_duration", f"no duration known for action(s) "
                                f"{', '.join(missing)}", "missing")
        return None
    return {mod: float(src.get(a, DEFAULT_DURATIONS.get(a))) for a, mod in action_modality.items()}
