"""Conversions between contract messages and the statistics core's types: ``Belief`` <->
``BeliefState``, ``ModelParams`` <-> ``ModelReply``."""

from __future__ import annotations

from shared.contract import messages as m
from shared.contract.errors import ContractError
from shared.model.params import Belief, ModelParams


def belief_state(belief: Belief) -> m.BeliefState:
    """What a message carries of a belief: observed modalities, posterior, particles."""
    return m.BeliefState(observed=list(belief.observed), posterior=belief.posterior,
                         particles=belief.particles)


def to_belief(state: m.BeliefState) -> Belief:
    return Belief(posterior=state.posterior, particles=state.particles,
                  observed=tuple(state.observed))


def model_reply(header: m.Header, params: ModelParams, action_modality=None,
                categories: list[str] | None = None) -> m.ModelReply:
    """A ``ModelReply`` carrying ``params`` (and the names of its categories)."""
    return m.ModelReply(header=header, model_id=params.model_id,
                        modalities=list(params.modalities), phi=list(params.phi),
                        beta=params.beta, lam=float(params.lam), weights=params.weights,
                        n_features=params.n_features,
                        action_modality=dict(action_modality or {}),
                        categories=list(categories or []),
                        vocab={mod: int(ph.shape[1]) for mod, ph in
                               zip(params.modalities, params.phi, strict=True)})


def model_params(msg: m.ModelReply) -> ModelParams:
    """The ModelParams a successful ``ModelReply`` carries."""
    if msg.error is not None:
        raise ContractError("error", f"model reply is an error: {msg.error.message}")
    return ModelParams(modalities=tuple(msg.modalities), phi=tuple(msg.phi), beta=msg.beta,
                       lam=msg.lam, weights=msg.weights, n_features=msg.n_features,
                       model_id=msg.model_id)
