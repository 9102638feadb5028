"""The sensing actions: the one table every world, service and the feature pipeline reads.

An entry (``SensingAction``) names an action, the one modality it senses (a key chunk and the
dataset file suffix: "v" vision, "h" haptic, "ah" sound while hitting, "as" sound while
shaking), its duration in simulated seconds (the action's cost to a planner) and the size of
that modality's codebook (its number of feature words). The table starts with the paper's four
actions; ``register_action`` adds one. Code that depends on more than names registers against
an entry: a MuJoCo primitive in ``sim.mujoco.actions`` (``@primitive``), a modality's
descriptor in ``shared.features.codebooks`` (``register_descriptor``).

``action_map`` and ``durations_by_modality`` turn what an ``EpisodeEvent`` announces into the
per-model maps every service uses, so inference, planner and replay agree on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from shared.contract.errors import ContractError
from shared.contract.keys import chunk


@dataclass(frozen=True)
class SensingAction:
    name: str            # the action (key chunk of raw/<action>)
    modality: str        # what it senses (key chunk of features/<modality>, file suffix)
    duration_s: float    # simulated seconds it takes
    codebook_size: int   # feature words of its modality


_ACTIONS: dict[str, SensingAction] = {}
#: action name -> its entry, in registration order (a read-only view of the live table).
ACTIONS = MappingProxyType(_ACTIONS)


def modality_action(modality: str) -> SensingAction | None:
    """The registered action that senses `modality` (None when none does)."""
    return next((a for a in _ACTIONS.values() if a.modality == modality), None)


def register_action(name: str, modality: str, duration_s: float,
                    codebook_size: int) -> SensingAction:
    """Add a sensing action to the table; ContractError naming what is wrong (a bad name, a
    taken action or modality, a duration that is not positive, a codebook size below 1)."""
    chunk(name, "action")
    chunk(modality, "modality")
    if name in _ACTIONS:
        raise ContractError("action", f"{name!r} is registered already", "duplicate")
    taken = modality_action(modality)
    if taken is not None:
        raise ContractError("modality", f"{modality!r} is sensed by {taken.name!r} already "
                            "(one action per modality)", "duplicate")
    if isinstance(duration_s, bool) or not isinstance(duration_s, int | float) or not (
            math.isfinite(duration_s) and duration_s > 0):
        raise ContractError("duration_s", f"must be a positive number of seconds, got "
                            f"{duration_s!r}")
    if isinstance(codebook_size, bool) or not isinstance(codebook_size, int) or codebook_size < 1:
        raise ContractError("codebook_size", f"must be an integer >= 1, got {codebook_size!r}")
    entry = SensingAction(name, modality, float(duration_s), codebook_size)
    _ACTIONS[name] = entry
    return entry


# The paper's actions, durations and codebook sizes.
register_action("look", "v", 2.0, 25)
register_action("grasp", "h", 3.0, 5)
register_action("hit", "ah", 1.5, 25)
register_action("shake", "as", 4.0, 25)


def codebook_sizes(modalities) -> dict[str, int]:
    """The registered codebook size of each modality (ContractError naming one no registered
    action senses)."""
    out = {}
    for mod in modalities:
        entry = modality_action(mod)
        if entry is None:
            raise ContractError("modality", f"{mod!r} is sensed by no registered action "
                                f"(registered: {', '.join(_ACTIONS)})", "unknown_name")
        out[mod] = entry.codebook_size
    return out


def action_map(modalities, given: dict[str, str] | None = None) -> dict[str, str]:
    """action -> modality for a model: the world's map if given, else the registered actions
    when each modality has one, else each action named after its modality."""
    mods = tuple(modalities)
    if given:
        out = {a: mod for a, mod in given.items() if mod in mods}
        if set(out.values()) == set(mods):
            return out
    entries = [modality_action(mod) for mod in mods]
    if all(e is not None for e in entries):
        return {e.name: e.modality for e in entries}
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
    """Seconds per modality: each action's announced duration, else its registered one. When
    some action has neither: a ContractError naming it if `required` (cost-aware planning, a
    time budget), else None (planning without durations)."""
    src = action_duration or {}
    missing = [a for a in action_modality if a not in src and a not in _ACTIONS]
    if missing:
        if required:
            raise ContractError("action_duration", f"no duration known for action(s) "
                                f"{', '.join(missing)}", "missing")
        return None
    return {mod: float(src[a] if a in src else _ACTIONS[a].duration_s)
            for a, mod in action_modality.items()}
