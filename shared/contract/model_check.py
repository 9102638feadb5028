"""Validation of a successful ``ModelReply``: shapes and values of the model it carries."""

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

