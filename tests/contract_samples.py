"""One valid instance of every contract message (for roundtrip tests of codec and bus)."""

from __future__ import annotations

import numpy as np

from shared.contract import messages as m


def samples(robot: str = "test_bot", source: str = "tests/p0") -> dict[str, m.Message]:
    h = m.header(robot, source, episode=3, step=2, seq=7)
    post = np.array([0.5, 0.3, 0.2])
    parts = np.array([[0.6, 0.3, 0.1], [0.4, 0.3, 0.3]])
    belief = m.BeliefState(observed=["v"], posterior=post, particles=parts)
    gains = {"grasp": m.Gain(0.4, 0.01), "hit": m.Gain(0.2, 0.02)}
    phi = [np.full((3, 4), 0.25), np.full((3, 2), 0.5)]
    out = [
        m.EpisodeEvent(header=h, event="start", object_id="object05", seed=11, world="dataset",
                       label=2, action_modality={"look": "v", "grasp": "h"},
                       action_duration={"look": 0.5, "grasp": 2.0}),
        m.RawSensing(header=h, object_id="object05", action="look", modality="v",
                     duration_s=0.5, data={"image": np.zeros((4, 4, 3), np.uint8),
                                           "audio": np.linspace(-1, 1, 8, dtype=np.float32)}),
        m.Features(header=h, object_id="object05", action="look", modality="v",
                   counts=np.array([0, 3, 1, 0])),
        m.BeliefMsg(header=h, belief=belief, model_id="m123", object_id="object05"),
        m.Decision(header=h, action="grasp", policy="greedy", gains=gains,
                   remaining=m.Gain(0.5, 0.03), n_evals=2, compute_ms=1.5, model_id="m123"),
        m.Status(header=h, service="planner", instance="p0", counters={"decisions": 4},
                 versions={"saguri": "0.1.0"}, model_id="m123", uptime_s=3.0),
        m.PlanQuery(header=h, observation={"v": np.array([0, 3, 1, 0])}, candidates=["grasp"],
                    seed=5, n_samples=50),
        m.PlanReply(header=h, action="grasp", policy="greedy", gains=gains,
                    remaining=m.Gain(0.5, 0.03), n_evals=2, compute_ms=1.0, model_id="m123"),
        m.PosteriorQuery(header=h, observation={"v": np.array([0, 3, 1, 0])}, seed=1),
        m.PosteriorReply(header=h, belief=belief, model_id="m123"),
        m.ModelQuery(header=h),
        m.ModelReply(header=h, model_id="m123", modalities=["v", "h"], phi=phi,
                     beta=np.array([0.45, 0.45, 0.1]), lam=1.0, weights=np.array([100.0, 50.0]),
                     n_features=np.array([100, 50]), action_modality={"look": "v"}),
    ]
    by_name = {type(x).__name__: x for x in out}
    by_name["ServedQuery"] = m.ServedQuery(header=h, kind="plan", client="cli/query",
                                           query=by_name["PlanQuery"],
                                           reply=by_name["PlanReply"])
    return by_name


def equal(a, b) -> bool:
    """Deep equality of messages holding numpy arrays."""
    import msgspec

    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and bool(np.array_equal(a, b)))
    if isinstance(a, msgspec.Struct):
        return type(a) is type(b) and all(equal(getattr(a, f), getattr(b, f))
                                          for f in a.__struct_fields__)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b
