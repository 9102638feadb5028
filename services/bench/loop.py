"""`saguri bench loop`: latency and throughput of the live agent on a real zenoh router.

Starts router + inference + planner with the launcher on a free loopback port (model: the
paper's data, trained once into a temp dir unless --model is given); the bench itself plays
sim driver + features. Measures
- decision latency in the live loop: ``Features`` published -> ``Decision`` received, over full
  4-modality episodes: median, p90, p99, decisions/s, and the first decision after launch and
  of each episode against the median (the services compile ahead: no warm-up here);
- remote plan query round trip minus the planner's own compute (``compute_ms``; target <= 1 ms);
- plan queries answered per second by 1 and by 2 planner instances serving the same key.
``--load N`` runs N CPU-burning processes beside all the measurements (not the launch).
"""

from __future__ import annotations

import contextlib
import json
import queue
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from services.bench.fleet import parse_robots
from services.bench.load import add_load_argument, check_load, cpu_load, load_average
from shared.bus.zconfig import free_loopback_port

HELP = "live-loop decision latency, remote-query overhead, decisions/s with 1 and 2 planners"
ROBOT = "bench_bot"


def add_arguments(p) -> None:
    p.add_argument("--model", default="", help="model directory (default: train one)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--queries", type=int, default=200)
    p.add_argument("--seconds", type=float, default=5.0, help="per throughput measurement")
    p.add_argument("--clients", type=int, default=4, help="concurrent query clients")
    p.add_argument("--samples", type=int, default=1000, help="posterior samples K")
    p.add_argument("--out", default=None, help="also write the numbers as JSON here")
    p.add_argument("--robots", default="", metavar="R,...",
                   help="instead: R simulated robots per run (e.g. 1,2,4,8) sharing 1 planner, "
                        "then 2 on one plan key, then 2 with a key each; --seconds per run")
    add_load_argument(p)


def _spec(path: Path, endpoint: str, sets: list[str], names: list[str], router: bool,
          robot: str = ROBOT) -> Path:
    lines = ["[launch]", f'robot = "{robot}"', f'connect = "{endpoint}"', "set = ["]
    lines += [f"  {json.dumps(s)}," for s in sets] + ["]"]
    if router:
        lines += ["[[process]]", 'name = "router"', 'service = "router"',
                  f'command = ["saguri", "router", "--listen", "{endpoint}"]']
    for n in names:
        lines += ["[[process]]", f'name = "{n}"', f'run = "{n.split("_")[0]}"',
                  'restart = "never"']
    path.write_text("\n".join(lines) + "\n")
    return path


def _live_latency(bus, world, episodes: int) -> dict:
    from shared.contract import decode, encode, keys
    from shared.contract import messages as m

    decisions: queue.Queue = queue.Queue()
    sub = bus.subscribe(keys.decision(ROBOT), lambda k, p: decisions.put((time.perf_counter(),
                                                                          p)))
    lat, compute, firsts = [], [], []
    ids = world.object_ids()
    t_start = time.perf_counter()
    for e in range(1, episodes + 1):
        oid = ids[(e - 1) % len(ids)]
        h = m.header(ROBOT, "bench/loop", e, 0)
        bus.publish(keys.episode(ROBOT), encode(m.EpisodeEvent(
            header=h, event="start", object_id=oid, seed=e, world=world.name,
            action_modality=dict(world.action_modality),
            action_duration=dict(world.action_duration), initial=["look"])))
        action, step = "look", 0
        while action is not None:
            mod = world.action_modality[action]
            f = m.Features(header=m.header(ROBOT, "bench/loop", e, step), object_id=oid,
                           action=action, modality=mod,
                           counts=world.perform(oid, action).data["counts"])
            t0 = time.perf_counter()
            bus.publish(keys.features(ROBOT, mod), encode(f))
            t1, payload = decisions.get(timeout=30)
            d = decode(payload, m.Decision)
            lat.append((t1 - t0) * 1e3)
            if step == 0:
                firsts.append(lat[-1])
            compute.append(d.compute_ms)
            action, step = d.action, step + 1
        bus.publish(keys.episode(ROBOT), encode(m.EpisodeEvent(
            header=m.header(ROBOT, "bench/loop", e, step), event="end", object_id=oid,
            seed=e, world=world.name, reason="done")))
    wall = time.perf_counter() - t_start
    sub.undeclare()
    med = statistics.median(lat)
    return {"decision_latency_ms_median": med,
            "decision_latency_ms_p90": float(np.percentile(lat, 90)),
            "decision_latency_ms_p99": float(np.percentile(lat, 99)),
            "decisions_per_s_live": len(lat) / wall,
            "first_decision_ms": lat[0], "first_decision_vs_median": lat[0] / med,
            "first_decision_of_episode_ms_median": statistics.median(firsts),
            "first_decision_of_episode_ms_max": max(firsts),
            "first_decision_of_episode_vs_median": statistics.median(firsts) / med,
            "planner_compute_ms_median": statistics.median(compute), "n_decisions": len(lat)}


def _query(world, i: int):
    from shared.contract import encode
    from shared.contract import messages as m

    ids = world.object_ids()
    oid = ids[i % len(ids)]
    bag = world.perform(oid, "look").data["counts"]
    return encode(m.PlanQuery(header=m.header(ROBOT, "bench/query", 0, 1),
                              observation={"v": bag}, seed=i))


def _belief_query(i: int, n_cat: int, k: int = 64):
    from shared.contract import encode
    from shared.contract import messages as m

    rng = np.random.default_rng(i)
    parts = rng.dirichlet(np.ones(n_cat), size=k)
    b = m.BeliefState(observed=["v"], posterior=parts.mean(axis=0), particles=parts)
    return encode(m.PlanQuery(header=m.header(ROBOT, "bench/query", 0, 1), belief=b, seed=i))


def _overhead(bus, world, n: int, small: int = 0) -> dict:
    """Round trip minus compute; ``small`` = C+1: tiny belief queries (64 particles)."""
    from shared.contract import decode, keys
    from shared.contract import messages as m

    over, rtt = [], []
    for i in range(n):
        payload = _belief_query(i, small) if small else _query(world, i)
        t0 = time.perf_counter()
        reply = decode(bus.query(keys.plan(ROBOT), payload, 10.0)[0], m.PlanReply)
        dt = (time.perf_counter() - t0) * 1e3
        rtt.append(dt)
        over.append(dt - reply.compute_ms)
    tag = "_small" if small else ""
    return {f"query_rtt_ms_median{tag}": statistics.median(rtt),
            f"query_overhead_ms_median{tag}": statistics.median(over)}


def _throughput(bus, world, clients: int, seconds: float) -> dict:
    from shared.contract import keys

    counts, replies = [0] * clients, [0] * clients
    stop = time.perf_counter() + seconds

    def work(c: int) -> None:
        i = c * 100000
        while time.perf_counter() < stop:
            replies[c] += len(bus.query(keys.plan(ROBOT), _query(world, i), 10.0))
            counts[c] += 1
            i += 1

    threads = [threading.Thread(target=work, args=(c,)) for c in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    dt = time.perf_counter() - t0
    return {"decisions_per_s": sum(counts) / dt, "replies_per_query": sum(replies) / max(1, sum(
        counts))}


def run(args) -> int:
    from services.launcher import Launcher, load_spec
    from shared.agentconfig import WorldConfig
    from shared.bus.zbus import ZenohBus
    from shared.config import BusConfig
    from sim.dataset_world import DatasetWorld
    from sim.training import train

    if args.robots:
        parse_robots(args.robots)  # a bad list fails before anything starts
    check_load(args.load)
    tmp = Path(tempfile.mkdtemp(prefix="saguri-bench-"))
    model = Path(args.model) if args.model else tmp / "model"
    if not args.model:
        train(model, WorldConfig(), progress=False)
    from shared.data.dataset import default_data_dir, load_dataset

    world = DatasetWorld(load_dataset(default_data_dir()), "test")
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    sets = [f"model.dir={model}", f"inference.n_samples={args.samples}",
            f"planner.n_samples={args.samples}"]
    if args.robots:
        return _report(_fleet(args, tmp, endpoint, sets, world), args.out)
    first = Launcher(load_spec(_spec(tmp / "a.toml", endpoint, sets, ["inference", "planner"],
                                     True)))
    second, load = None, contextlib.ExitStack()
    n_load = check_load(args.load)
    result: dict = {"samples": args.samples, "clients": args.clients, "load": n_load,
                    "load_average_before": load_average()}
    try:
        first.start(None)
        load.enter_context(cpu_load(n_load))
        with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
            # no warm-up of our own: ready services must decide at once (first_decision_ms)
            result |= _live_latency(bus, world, args.episodes)
            result |= _overhead(bus, world, args.queries)
            n_cat = len(json.loads((model / "train.json").read_text())["category_groups"]) + 1
            result |= _overhead(bus, world, args.queries, small=n_cat)
            one = _throughput(bus, world, args.clients, args.seconds)
            second = Launcher(load_spec(_spec(tmp / "b.toml", endpoint, sets, ["planner_b"],
                                              False)))
            second.start(None)
            _overhead(bus, world, 10)
            two = _throughput(bus, world, args.clients, args.seconds)
        result |= {"decisions_per_s_1_planner": one["decisions_per_s"],
                   "decisions_per_s_2_planners": two["decisions_per_s"],
                   "replies_per_query_2_planners": two["replies_per_query"]}
    finally:
        load.close()
        if second is not None:
            second.stop()
        first.stop()
    result["load_average_after"] = load_average()
    return _report(result, args.out)


def _report(result: dict, out) -> int:
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v
                      for k, v in result.items()}, indent=2))
    if out:
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


def _fleet(args, tmp: Path, endpoint: str, sets: list[str], world) -> dict:
    """R robots sharing 1 planner, 2 on one key, 2 with a key each (services.bench.fleet)."""
    from services.bench.fleet import ROBOT_B, PlannerCounters, measure
    from services.launcher import Launcher, load_spec
    from shared.bus.zbus import ZenohBus
    from shared.config import BusConfig

    counts = parse_robots(args.robots)
    n_load = check_load(args.load)
    result: dict = {"samples": args.samples, "seconds_per_run": args.seconds, "load": n_load,
                    "load_average_before": load_average(), "runs": []}

    def launch(name, process, router=False, robot=ROBOT):
        launcher = Launcher(load_spec(_spec(tmp / f"fleet_{name}.toml", endpoint, sets,
                                            [process], router, robot)))
        launchers.append(launcher)
        launcher.start(None)
        return launcher

    launchers: list = []
    try:
        launch("a", "planner", router=True)
        with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus, \
                cpu_load(n_load):
            counters = PlannerCounters(bus)
            result["runs"] += measure(endpoint, world, counts, args.seconds, 1, counters)
            same_key = launch("b", "planner_b")
            result["runs"] += measure(endpoint, world, counts, args.seconds, 2, counters)
            same_key.stop()
            launch("c", "planner_c", robot=ROBOT_B)
            result["runs"] += measure(endpoint, world, counts, args.seconds, 2, counters,
                                      (ROBOT, ROBOT_B))
    finally:
        for launcher in reversed(launchers):
            launcher.stop()
    result["each_decision_once"] = all(r["each_decision_once"] for r in result["runs"])
    result["load_average_after"] = load_average()
    return result
