"""`saguri bench loop --robots R,...`: R simulated robots on one router share one planner pool.

Every robot is its own zenoh session and thread; it runs episodes on the dataset world (no
rendering): start from looking, then per step one plan query with every bag observed so far,
its episode seed and the step (the planner recognises the bags and chooses the next action),
perform the chosen action, until the planner stops. The pool is 1 planner, then 2 serving the
same plan key (zenoh routes each query to one queryable, always the same one), then 2 with a
key each, robot i querying planner i mod 2. Reported per (planners, R):
decisions/s over all robots, decision latency p50 / p99 (query sent -> reply), and the check
that each decision was made exactly once: every query got exactly one reply, and the planners'
own ``queries_ok`` counters (from their status heartbeats) grew by exactly the number of
queries sent.
"""

from __future__ import annotations

import statistics
import threading
import time

import numpy as np

from shared.errors import UsageError

ROBOT = "bench_bot"  # the pool's key: every robot's plan queries go to saguri/@v1/<ROBOT>/plan
ROBOT_B = "bench_bot_b"  # a second planner's own key (the "key per planner" layout)


def parse_robots(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values or any(r < 1 or r > 64 for r in values):
        raise UsageError(f"--robots must be a comma-separated list of robot counts in 1..64, "
                         f"got {text!r}")
    return values


class PlannerCounters:
    """The latest ``queries_ok`` of every planner instance, from its status heartbeats."""

    def __init__(self, bus):
        from shared.contract import decode, keys
        from shared.contract import messages as m

        self.latest: dict[str, tuple[int, int]] = {}  # instance -> (stamp_ns, queries_ok)
        self.cond = threading.Condition()

        def on_status(key, payload):
            s = decode(payload, m.Status)
            with self.cond:
                self.latest[s.instance] = (s.header.stamp_ns, s.counters.get("queries_ok", 0))
                self.cond.notify_all()

        self.subs = [bus.subscribe(keys.status(r, "planner"), on_status)
                     for r in (ROBOT, ROBOT_B)]

    def total_after(self, t_ns: int, n_instances: int, timeout: float = 15.0) -> dict:
        """Every instance's counter from a heartbeat sent after t_ns (waits for them)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                fresh = {i: c for i, (st, c) in self.latest.items() if st > t_ns}
                if len(fresh) >= n_instances or time.monotonic() > deadline:
                    return fresh
                self.cond.wait(0.2)


def _robot(endpoint: str, index: int, world, stop_at: float, out: dict,
           pool: tuple[str, ...]) -> None:
    from shared.bus.zbus import ZenohBus
    from shared.config import BusConfig
    from shared.contract import decode, encode, keys
    from shared.contract import messages as m

    key_robot = pool[index % len(pool)]  # the header names the key's robot, the source us
    ids = world.object_ids()
    lat, replies, queries, episodes, errors = [], [], 0, 0, []
    with ZenohBus.open(BusConfig(robot=key_robot, connect=[endpoint])) as bus:
        while time.perf_counter() < stop_at:
            episodes += 1
            oid = ids[(index * 7 + episodes) % len(ids)]
            seed = index * 100_000 + episodes
            obs = {"v": world.perform(oid, "look").data["counts"]}
            step = 1
            while time.perf_counter() < stop_at:
                q = m.PlanQuery(header=m.header(key_robot, f"bench/robot{index}", episodes,
                                                step), observation=dict(obs), seed=seed)
                t0 = time.perf_counter()
                got = bus.query(keys.plan(key_robot), encode(q), 30.0)
                lat.append((time.perf_counter() - t0) * 1e3)
                queries += 1
                replies.append(len(got))
                if len(got) != 1:
                    break
                reply = decode(got[0], m.PlanReply)
                if reply.error is not None:
                    errors.append(reply.error.message)
                    break
                if reply.action is None:
                    break
                obs[world.action_modality[reply.action]] = world.perform(
                    oid, reply.action).data["counts"]
                step += 1
    out[index] = {"latency_ms": lat, "replies": replies, "queries": queries,
                  "episodes": episodes, "errors": errors}


def run_fleet(endpoint: str, world, robots: int, seconds: float,
              pool: tuple[str, ...] = (ROBOT,)) -> dict:
    """`robots` robots for `seconds`; robot i queries the plan key of pool[i % len(pool)]."""
    out: dict = {}
    stop_at = time.perf_counter() + seconds
    threads = [threading.Thread(target=_robot, args=(endpoint, i, world, stop_at, out, pool))
               for i in range(robots)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    lat = [x for r in out.values() for x in r["latency_ms"]]
    replies = [x for r in out.values() for x in r["replies"]]
    n = sum(r["queries"] for r in out.values())
    return {"robots": robots, "decisions": n, "decisions_per_s": n / wall,
            "latency_ms_p50": statistics.median(lat) if lat else None,
            "latency_ms_p99": float(np.percentile(lat, 99)) if lat else None,
            "episodes": sum(r["episodes"] for r in out.values()),
            "queries_without_exactly_one_reply": sum(1 for x in replies if x != 1),
            "error_replies": sum(len(r["errors"]) for r in out.values()),
            "first_error": next((r["errors"][0] for r in out.values() if r["errors"]), None)}


def measure(endpoint: str, world, robot_counts: list[int], seconds: float,
            n_planners: int, counters: PlannerCounters,
            pool: tuple[str, ...] = (ROBOT,)) -> list[dict]:
    """One fleet run per robot count, each checked against the planners' counters."""
    rows = []
    before = counters.total_after(time.time_ns(), n_planners)
    for r in robot_counts:
        row = run_fleet(endpoint, world, r, seconds, pool)
        after = counters.total_after(time.time_ns(), n_planners)
        made = sum(after.values()) - sum(before.get(i, 0) for i in after)
        row |= {"planners": n_planners, "plan_keys": len(pool),
                "decisions_made_by_planners": made,
                "per_planner": {i: c - before.get(i, 0) for i, c in after.items()},
                "each_decision_once": made == row["decisions"] and row["error_replies"] == 0
                and row["queries_without_exactly_one_reply"] == 0}
        rows.append(row)
        before = after
    return rows
