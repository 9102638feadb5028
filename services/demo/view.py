"""What `saguri demo` watches on the bus (episodes, beliefs, decisions) and its report."""

from __future__ import annotations

import threading
import time

import numpy as np

from shared.contract import decode, keys
from shared.contract import messages as m


class Collector:
    """Declares alive/observer/demo (the sim driver waits for it) and gathers every episode."""

    def __init__(self, bus, robot: str):
        self.robot = robot
        self.lock = threading.Lock()
        self.raw: list[tuple[str, bytes]] = []
        self.done = threading.Event()
        for k in (keys.episode(robot), keys.decision(robot), keys.belief(robot),
                  keys.status(robot, "simdriver")):
            bus.subscribe(k, self._on)
        self.token = bus.token(keys.alive(robot, "observer", "demo"))
        self.episodes: dict[int, dict] = {}

    def _on(self, key: str, payload: bytes) -> None:  # zenoh thread: only store
        if key.endswith("/status/simdriver"):
            if b"done" in payload:
                self.done.set()
            return
        with self.lock:
            self.raw.append((key, payload))

    def wait(self, timeout: float) -> bool:
        ok = self.done.wait(timeout)
        time.sleep(0.2)  # the last end event may trail the status
        self._decode()
        self.token.undeclare()
        return ok and all(e.get("end") for e in self.episodes.values())

    def abnormal(self) -> list[tuple[int, str]]:
        """(episode, why) of every episode that ended abnormally or did not end."""
        return [(n, e["end"].abnormal if "end" in e else "not ended")
                for n, e in sorted(self.episodes.items())
                if "start" in e and ("end" not in e or e["end"].abnormal)]

    def _decode(self) -> None:
        with self.lock:
            raw = list(self.raw)
        for key, payload in raw:
            kind = keys.parse(key).kind
            msg = decode(payload, {"episode": m.EpisodeEvent, "decision": m.Decision,
                                   "belief": m.BeliefMsg}[kind])
            e = self.episodes.setdefault(msg.header.episode, {"decisions": [], "beliefs": []})
            if kind == "episode":
                e[msg.event] = msg
            elif kind == "decision":
                e["decisions"].append(msg)
            else:
                e["beliefs"].append(msg)


def _name(meta: dict, k: int, n_cat: int) -> str:
    if k >= n_cat:
        return "new"
    g = meta["category_groups"].get(str(k), 0)
    return meta["group_names"].get(str(g), f"group {g}")


def rows(collector: Collector, meta: dict) -> list[dict]:
    n_cat = meta["n_categories"]
    out = []
    for i in sorted(collector.episodes):
        e = collector.episodes[i]
        start, end = e.get("start"), e.get("end")
        if start is None:
            continue
        ds = sorted({d.header.step: d for d in e["decisions"]}.values(),
                    key=lambda d: d.header.step)
        mass: dict[str, float] = {}  # model categories of one reference category add up
        if e["beliefs"]:
            post = max(e["beliefs"], key=lambda b: b.header.step).belief.posterior
            for k, p in enumerate(post):
                name = _name(meta, k, n_cat)
                mass[name] = mass.get(name, 0.0) + float(p)
        top = sorted(mass, key=lambda k: -mass[k])[:2]
        truth = meta["group_names"].get(str(start.label), f"group {start.label}")
        chosen = [(d.action, d.gains[d.action].value) for d in ds if d.action]
        abnormal = end.abnormal if end is not None else "not ended"
        out.append({"object": start.object_id, "truth": truth,
                    "actions": [(a, None) for a in start.initial] + chosen,
                    "top2": [(k, mass[k]) for k in top], "correct": bool(top) and
                    top[0] == truth and not abnormal,
                    "ms": float(np.mean([d.compute_ms for d in ds])) if ds else 0.0,
                    "decision_ms": [d.compute_ms for d in ds],
                    "stop": ds[-1].reason if ds else "", "seed": start.seed,
                    "episode": i, "abnormal": abnormal,
                    "unobserved": list(end.unobserved) if end is not None else []})
    return out


def print_report(collector: Collector, meta: dict, timings: dict) -> None:
    table = rows(collector, meta)
    print(f"\nmodel {meta['model_id']} ({meta['world']} world, {meta['n_categories']} categories, "
          f"training ARI {meta['training_ari']})\n")
    head = f"{'object':9s} {'true category':14s} {'actions (IG nats)':42s} " \
           f"{'posterior top-2':34s} {'ok':3s} {'ms/dec':>6s}"
    print(head)
    print("-" * len(head))
    for r in table:
        acts = " ".join(a if g is None else f"{a}({g:.2f})" for a, g in r["actions"])
        top = ", ".join(f"{n} {p:.2f}" for n, p in r["top2"]) or "(no belief)"
        ok = "ABN" if r["abnormal"] else "yes" if r["correct"] else "NO"
        print(f"{r['object']:9s} {r['truth']:14s} {acts:42s} {top:34s} "
              f"{ok:3s} {r['ms']:6.1f}")
    for r in (r for r in table if r["abnormal"]):
        print(f"ABN: episode {r['episode']} ({r['object']}) ended abnormally: {r['abnormal']}"
              + (f"; no decision used the observation of {', '.join(r['unobserved'])}"
                 if r["unobserved"] else ""))
    n = len(table)
    acc = sum(r["correct"] for r in table) / n if n else 0.0
    mean_actions = float(np.mean([len(r["actions"]) for r in table])) if n else 0.0
    print(f"\naccuracy {acc:.2f} ({sum(r['correct'] for r in table)}/{n}); mean actions per "
          f"object {mean_actions:.2f} (of 4, including the initial look)")
    every = [x for r in table for x in r["decision_ms"]]
    firsts = [r["decision_ms"][0] for r in table if r["decision_ms"]]
    if every:
        print(f"planner time per decision: median {np.median(every):.1f} ms; first of an "
              f"episode: median {np.median(firsts):.1f} ms, the very first "
              f"{firsts[0]:.1f} ms, max {max(firsts):.1f} ms")
    print("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
