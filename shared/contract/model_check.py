"""Validation of ``ModelReply`` and conversion to/from ``shared.model.params.ModelParams``."""

from __future__ import annotations

import numpy as np

from shared.contract import validate as v
from shared.contract.errors import ContractError


def check_model_reply(msg) -> None:
    v.name("model_id", msg.model_id)
    m = len(msg.modalities)
    if m == 0:
        raise ContractError("modalities", "required in a successful reply")
    if len(set(msg.modalities)) != m:
        raise ContractError("modalities", "lists a modality twice")
    if len(msg.phi) != m:
        raise ContractError("phi", f"has {len(msg.phi)} arrays for {m} modalities")
    if msg.beta is None or msg.weights is None or msg.n_features is None:
        missing = [f for f in ("beta", "weights", "n_features") if getattr(msg, f) is None]
        raise ContractError(missing[0], "required in a successful reply")
    msg.beta = v.probabilities("beta", msg.beta, 1)
    c1 = msg.beta.shape[0]
    msg.phi = [v.probabilities(f"phi[{i}]", p, 2) for i, p in enumerate(msg.phi)]
    for i, p in enumerate(msg.phi):
        if p.shape[0] != c1:
            raise ContractError(f"phi[{i}]", f"has {p.shape[0]} rows, beta has {c1}")
    v.number("lam", msg.lam)
    if msg.lam <= 0:
        raise ContractError("lam", "must be > 0")
    msg.weights = v.real("weights", msg.weights, 1)
    if msg.weights.shape != (m,) or np.any(msg.weights <= 0):
        raise ContractError("weights", f"must be {m} positive values")
    msg.n_features = v.counts("n_features", msg.n_features)
    if msg.n_features.shape != (m,):
        raise ContractError("n_features", f"must have {m} entries")


def model_reply(header, params, action_modality=None):
    """A ``ModelReply`` carrying ``params`` (a ModelParams)."""
    from shared.contract.messages import ModelReply

    return ModelReply(header=header, model_id=params.model_id,
                      modalities=list(params.modalities), phi=list(params.phi),
                      beta=params.beta, lam=float(params.lam), weights=params.weights,
                      n_features=params.n_features, action_modality=dict(action_modality or {}))


def model_params(msg):
    """The ModelParams a successful ``ModelReply`` carries."""
    from shared.model.params import ModelParams

    if msg.error is not None:
        raise ContractError("error", f"model reply is an error: {msg.error.message}")
    return ModelParams(modalities=tuple(msg.modalities), phi=tuple(msg.phi), beta=msg.beta,
                       lam=msg.lam, weights=msg.weights, n_features=msg.n_features,
                       model_id=msg.model_id)
