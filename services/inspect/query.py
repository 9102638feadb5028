"""Questions to the running system (``saguri query posterior|model|plan``, ``saguri plan``).

``resolve_robot`` finds the robot to ask when none is given: the only one whose ``service``
holds a liveliness token. The ``ask_*`` functions send one query and return the validated
reply (``QueryError`` when nobody answers or the reply is an error).
"""

from __future__ import annotations

import numpy as np

from shared.bus.base import QueryError
from shared.bus.service import request
from shared.contract import keys
from shared.contract import messages as m

SOURCE = "cli/query"


def resolve_robot(bus, service: str, given: str | None) -> str:
    """``given``, else the robot of the one live ``service``; ``QueryError`` naming the
    problem if there is none or several."""
    if given:
        return keys.chunk(given, "robot")
    robots = sorted({t.split("/")[2] for t in bus.alive(keys.alive("*", service, "*"))})
    if not robots:
        raise QueryError(f"no {service} is alive on the bus (is the system launched, and is "
                         f"--connect the router's endpoint?)")
    if len(robots) > 1:
        raise QueryError(f"{service}s of several robots are alive ({', '.join(robots)}): "
                         f"choose one with --robot")
    return robots[0]


def ask_plan(bus, robot: str, observation: dict[str, np.ndarray], timeout: float,
             policy: str = "greedy", seed: int = 0, step: int = 1,
             candidates: list[str] | None = None, n_samples: int | None = None,
             retry: bool = True) -> m.PlanReply:
    """``retry``: ask again while no planner answers or it is busy (another replica takes
    over from one that died), until ``timeout``."""
    q = m.PlanQuery(header=m.header(robot, SOURCE, 0, step), observation=observation,
                    policy=policy, candidates=candidates, seed=seed, n_samples=n_samples)
    return request(bus, keys.plan(robot), q, m.PlanReply, timeout, retry=retry)


def ask_posterior(bus, robot: str, observation: dict[str, np.ndarray] | None, timeout: float,
                  seed: int = 0, n_samples: int | None = None) -> m.PosteriorReply:
    q = m.PosteriorQuery(header=m.header(robot, SOURCE), observation=observation or None,
                         seed=seed, n_samples=n_samples)
    return request(bus, keys.posterior(robot), q, m.PosteriorReply, timeout)


def ask_model(bus, robot: str, timeout: float, model_id: str | None = None) -> m.ModelReply:
    q = m.ModelQuery(header=m.header(robot, SOURCE), model_id=model_id)
    return request(bus, keys.model(robot), q, m.ModelReply, timeout)


def plan_json(reply: m.PlanReply) -> dict:
    return {"action": reply.action, "policy": reply.policy,
            "gains": {a: [g.value, g.stderr] for a, g in reply.gains.items()},
            "remaining": [reply.remaining.value, reply.remaining.stderr],
            "n_evals": reply.n_evals, "compute_ms": reply.compute_ms,
            "model_id": reply.model_id, "planner": reply.header.source,
            "category": reply.category}


def plan_lines(reply: m.PlanReply) -> list[str]:
    out = [f"next action: {reply.action or 'stop'}   (policy {reply.policy}, model "
           f"{reply.model_id}, {reply.compute_ms:.1f} ms on {reply.header.source})"]
    for a, g in sorted(reply.gains.items(), key=lambda kv: -kv[1].value):
        out.append(f"  {a:8s} IG {g.value:7.3f} +- {g.stderr:.3f} nats")
    out.append(f"expected remaining divergence: {reply.remaining.value:.3f} +- "
               f"{reply.remaining.stderr:.3f} nats")
    if reply.category:
        out.append(f"most probable category now: {reply.category}")
    return out


def model_json(reply: m.ModelReply) -> dict:
    """What a client needs to talk to the system, from the model reply."""
    n_cat = int(reply.beta.shape[0]) - 1
    return {"model_id": reply.model_id, "served_by": reply.header.source,
            "n_categories": n_cat,
            "modalities": {mod: int(ph.shape[1]) for mod, ph in
                           zip(reply.modalities, reply.phi, strict=True)},
            "action_modality": dict(reply.action_modality),
            "categories": list(reply.categories),
            "weights": [float(w) for w in reply.weights],
            "category_weights": [round(float(b), 6) for b in reply.beta]}


def model_lines(reply: m.ModelReply) -> list[str]:
    d = model_json(reply)
    out = [f"model {d['model_id']} (served by {d['served_by']}): {d['n_categories']} "
           f"categories + 1 for a new one"]
    out.append("modalities (vocabulary size): " + ", ".join(
        f"{mod} ({v})" for mod, v in d["modalities"].items()))
    out.append("actions -> modality: " + (", ".join(
        f"{a} -> {mod}" for a, mod in d["action_modality"].items()) or "(not announced)"))
    if d["categories"]:
        out.append("categories: " + ", ".join(d["categories"]))
    return out


def posterior_json(reply: m.PosteriorReply) -> dict:
    b = reply.belief
    return {"model_id": reply.model_id, "observed": list(b.observed),
            "posterior": [round(float(p), 6) for p in b.posterior],
            "categories": list(reply.categories),
            "n_particles": int(b.particles.shape[0]), "served_by": reply.header.source}


def posterior_lines(reply: m.PosteriorReply) -> list[str]:
    d = posterior_json(reply)
    out = [f"posterior of model {d['model_id']} given {', '.join(d['observed']) or 'nothing'}"
           f" ({d['n_particles']} particles, {d['served_by']}):"]
    order = sorted(range(len(d["posterior"])), key=lambda k: -d["posterior"][k])
    names = d["categories"] or [f"category {k}" for k in range(len(d["posterior"]))]
    width = max(len(x) for x in names)
    for k in order:
        p = d["posterior"][k]
        out.append(f"  {names[k]:{width}s}  {p:.4f}  {'#' * round(p * 40)}")
    return out
