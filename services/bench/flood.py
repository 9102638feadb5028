"""`saguri bench faults --flood`: plan queries at a multiple of the planner's capacity beside
live episodes.

Starts router, features, inference, planner and sim driver (dataset world, one episode after
the other for the whole run) on a free loopback port; the bench plays a remote client. In one
run, in this order:

1. capacity: plan queries answered per second by ``--clients`` closed-loop clients (each
   sends its next query when the last is answered), before the episodes start (the flood's
   reference) and beside them;
2. baseline: live decisions per second with no queries, then the round trip of a query sent
   alone (one per second, ``--probes`` of them);
3. flood: queries sent open-loop at ``--factor`` x the first capacity for ``--seconds``, each
   carrying its timeout (``--query-timeout``): answered, refused ``busy``, refused otherwise,
   or nothing / a timeout (the target: every one answered or busy within its timeout); live
   decisions per second meanwhile, as a ratio to the baseline (target >= 0.8);
4. recovery (target <= 1 s): from the flood's last query, until every flood query has its
   reply and the live decisions per second (over the next 1 s) are back to 80 % of the
   baseline; then the round trip of a fresh query, and the live rate in the 5 s after;
5. the largest legal queries (20,000 particles, 20,000 samples): their reply and round trip,
   and the longest wait between two live decisions around them.
"""

from __future__ import annotations

import json
import statistics
import threading
import time
from pathlib import Path

import numpy as np

ROBOT = "flood_bot"
SOURCE = "bench/flood"
STACK = ("features", "inference", "planner", "simdriver")


def spec_file(path: Path, endpoint: str, sets: list[str], names: list[str],
              restart: str = "never", robot: str = ROBOT, router: bool = True,
              args: dict[str, list[str]] | None = None, backoff_s=(0.5, 10.0)) -> Path:
    """A launch spec: a router on ``endpoint`` (unless ``router`` is False: the caller runs
    one), then ``names`` (``planner_b`` runs a planner), with ``args`` per name."""
    lines = ["[launch]", f'robot = "{robot}"', f'connect = "{endpoint}"',
             "ready_timeout_s = 180", "grace_s = 10", f"backoff_s = {list(backoff_s)}",
             "set = [", *(f"  {json.dumps(s)}," for s in sets), "]"]
    if router:
        lines += ["[[process]]", 'name = "router"', 'service = "router"', 'restart = "never"',
                  f'command = ["saguri", "router", "--listen", "{endpoint}"]']
    for name in names:
        lines += ["[[process]]", f'name = "{name}"', f'run = "{name.split("_")[0]}"',
                  f'restart = "{restart}"', f"args = {json.dumps((args or {}).get(name, []))}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def stack_sets(model: Path, data: Path, samples: int) -> list[str]:
    return [f"model.dir={model}", f"world.data={data}", 'world.kind="dataset"',
            "episode.objects=[]", "episode.seed=5", "episode.repeat=0",
            'episode.wait_for=["features","inference","planner","observer"]',
            f"inference.n_samples={samples}", f"planner.n_samples={samples}",
            "bus.heartbeat_s=0.5"]


class Decisions:
    """Receive times of the planner's live decisions."""

    def __init__(self, bus, robot: str = ROBOT):
        from shared.contract import keys

        self.times: list[float] = []
        self._sub = bus.subscribe(keys.decision(robot), lambda k, p: self.times.append(
            time.monotonic()))

    def rate(self, t0: float, t1: float) -> float:
        return sum(t0 <= t < t1 for t in self.times) / max(t1 - t0, 1e-9)

    def longest_gap(self, t0: float, t1: float) -> float:
        ts = [t0, *(t for t in self.times if t0 <= t < t1), t1]
        return max(b - a for a, b in zip(ts, ts[1:], strict=False))

    def wait_for(self, n: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while len(self.times) < n:
            if time.monotonic() > deadline:
                raise RuntimeError(f"only {len(self.times)} live decisions in {timeout:g} s")
            time.sleep(0.05)

    def close(self) -> None:
        self._sub.undeclare()


def plan_payloads(world, n: int, timeout_s: float | None, robot: str = ROBOT) -> list[bytes]:
    """``n`` plan queries of a 'look' bag each (different objects and seeds)."""
    from shared.contract import encode
    from shared.contract import messages as m

    ids = world.object_ids()
    return [encode(m.PlanQuery(header=m.header(robot, SOURCE, 0, 1), seed=i, timeout_s=timeout_s,
                               observation={"v": world.perform(ids[i % len(ids)],
                                                               "look").data["counts"]}))
            for i in range(n)]


def outcome(raw: bytes | None) -> str:
    """ok | <error code> of a plan reply's bytes; ``none`` for no reply."""
    from shared.contract import ContractError, decode
    from shared.contract import messages as m

    if raw is None:
        return "none"
    try:
        reply = decode(raw, m.PlanReply)
    except ContractError:
        return "undecodable"
    return "ok" if reply.error is None else reply.error.code


class OpenLoop:
    """Queries sent without waiting for their replies; each one's outcome and round trip."""

    def __init__(self, session, key: str):
        self.session, self.key = session, key
        self.sent: list[float] = []
        self.results: dict[int, tuple[str, float]] = {}
        self._lock = threading.Lock()

    def send(self, payload: bytes, timeout: float) -> None:
        import zenoh

        i, t0 = len(self.sent), time.monotonic()
        self.sent.append(t0)
        got: list = []

        def on_reply(reply) -> None:
            if not got:  # the first reply counts
                got.append((reply.ok.payload.to_bytes() if reply.ok is not None else None,
                            reply.err is not None, time.monotonic()))

        def on_done() -> None:
            t = time.monotonic()
            if not got:
                what = ("none", t)
            elif got[0][1]:
                what = ("timeout", got[0][2])  # zenoh's own error reply: the timeout passed
            else:
                what = (outcome(got[0][0]), got[0][2])
            with self._lock:
                self.results[i] = (what[0], what[1] - t0)

        self.session.get(self.key, zenoh.handlers.Callback(on_reply, on_done), payload=payload,
                         timeout=timeout)

    def wait(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while len(self.results) < len(self.sent) and time.monotonic() < deadline:
            time.sleep(0.05)

    def summary(self, timeout: float) -> dict:
        counts: dict[str, int] = {}
        late = 0
        for what, rtt in self.results.values():
            counts[what] = counts.get(what, 0) + 1
            late += rtt > timeout
        rtts = sorted(r for w, r in self.results.values() if w in ("ok", "busy"))
        busy = sorted(r for w, r in self.results.values() if w == "busy")
        return {"sent": len(self.sent), "outcomes": counts,
                "unfinished": len(self.sent) - len(self.results), "after_timeout": late,
                "answered_or_busy": counts.get("ok", 0) + counts.get("busy", 0),
                "busy_reply_ms_median": statistics.median(busy) * 1e3 if busy else None,
                "reply_ms_p99": float(np.percentile(rtts, 99)) * 1e3 if rtts else None}


def capacity(bus, key: str, payloads: list[bytes], clients: int, seconds: float) -> float:
    """Plan queries answered ok per second by closed-loop clients."""
    ok = [0] * clients
    stop = time.monotonic() + seconds

    def work(c: int) -> None:
        i = c
        while time.monotonic() < stop:
            try:
                ok[c] += outcome(bus.query(key, payloads[i % len(payloads)], 30.0)[0]) == "ok"
            except Exception:  # noqa: BLE001 - a failed query counts as not answered
                pass
            i += clients

    threads = [threading.Thread(target=work, args=(c,)) for c in range(clients)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return sum(ok) / (time.monotonic() - t0)


def probe(bus, key: str, payload: bytes, timeout: float) -> tuple[str, float]:
    t0 = time.monotonic()
    try:
        raw = bus.query(key, payload, timeout)[0]
    except Exception:  # noqa: BLE001 - no reply
        return "none", time.monotonic() - t0
    return outcome(raw), time.monotonic() - t0


def planner_counters(bus, timeout: float = 5.0) -> dict[str, dict]:
    """Each planner's counters from its next heartbeat."""
    from shared.contract import ContractError, decode, keys
    from shared.contract import messages as m

    got: dict[str, dict] = {}

    def on(key, payload):
        try:
            st = decode(payload, m.Status)
        except ContractError:
            return
        got[st.instance] = dict(st.counters)

    sub = bus.subscribe(keys.status(ROBOT, "planner"), on)
    deadline = time.monotonic() + timeout
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.undeclare()
    return got


def _largest(bus, key: str, world, decisions: Decisions, n_cat: int, timeout: float) -> dict:
    """The largest queries the contract admits, asked as ``saguri plan`` does (again while
    busy): their replies, and the live loop around them."""
    from shared.bus.base import QueryError
    from shared.bus.client import request
    from shared.contract import messages as m

    rng = np.random.default_rng(0)
    parts = rng.dirichlet(np.ones(n_cat), size=20_000)
    bag = world.perform(world.object_ids()[0], "look").data["counts"]
    queries = {
        "belief_20000_particles": m.PlanQuery(
            header=m.header(ROBOT, SOURCE, 0, 1), belief=m.BeliefState(
                observed=["v"], posterior=parts.mean(axis=0), particles=parts)),
        "observation_20000_samples": m.PlanQuery(
            header=m.header(ROBOT, SOURCE, 0, 1), n_samples=20_000, observation={"v": bag})}
    out = {}
    for name, q in queries.items():
        t0 = time.monotonic()
        try:
            reply = request(bus, key, q, m.PlanReply, timeout, retry=True)
            what, compute_ms = "ok", reply.compute_ms
        except QueryError as e:
            what, compute_ms = e.code, None
        rtt = time.monotonic() - t0
        time.sleep(1.0)  # the live loop after it, for its longest gap
        out[name] = {"reply": what, "rtt_ms": rtt * 1e3, "compute_ms": compute_ms,
                     "longest_decision_gap_s": decisions.longest_gap(t0, time.monotonic())}
    return out


def flood(tmp: Path, model: Path, data: Path, factor: float = 10.0, seconds: float = 60.0,
          query_timeout: float = 5.0, clients: int = 2, samples: int = 1000,
          capacity_s: float = 10.0, baseline_s: float = 20.0, probes: int = 10) -> dict:
    from services.launcher import Launcher, load_spec
    from shared.bus.zbus import ZenohBus
    from shared.bus.zconfig import free_loopback_port
    from shared.config import BusConfig
    from shared.contract import keys
    from shared.data.dataset import load_dataset
    from shared.model.params import ModelParams
    from sim.dataset_world import DatasetWorld

    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "logs").mkdir(exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    launcher = Launcher(load_spec(spec_file(tmp / "flood.toml", endpoint,
                                            stack_sets(model, data, samples), list(STACK))),
                        log_dir=tmp / "logs")
    world = DatasetWorld(load_dataset(data), "test")
    key = keys.plan(ROBOT)
    payloads = plan_payloads(world, 64, query_timeout)
    r: dict = {"factor": factor, "seconds": seconds, "query_timeout_s": query_timeout,
               "samples": samples, "clients": clients}
    try:
        launcher.start(None)
        with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
            decisions = Decisions(bus)
            capacity(bus, key, payloads, clients, 2.0)  # warm up (routes, caches)
            r["capacity_per_s"] = cap = capacity(bus, key, payloads, clients, capacity_s)
            token = bus.token(keys.alive(ROBOT, "observer", "flood"))  # episodes start
            decisions.wait_for(10, 120)
            r["capacity_beside_live_per_s"] = capacity(bus, key, payloads, clients, capacity_s)
            t0 = time.monotonic()
            time.sleep(baseline_s)  # the live loop alone
            t1 = time.monotonic()
            r |= {"baseline_decisions_per_s": decisions.rate(t0, t1),
                  "baseline_longest_decision_gap_s": decisions.longest_gap(t0, t1)}
            rtts = []
            for i in range(probes):
                what, rtt = probe(bus, key, payloads[i % 64], query_timeout)
                rtts.append(rtt if what == "ok" else float("inf"))
                time.sleep(max(0.0, t1 + i + 1 - time.monotonic()))
            r["baseline_query_ms_median"] = statistics.median(rtts) * 1e3
            rate = factor * cap
            sender = OpenLoop(bus.session, key)
            start = time.monotonic()
            n = int(rate * seconds)
            for i in range(n):
                wait = start + i / rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                sender.send(payloads[i % 64], query_timeout)
            end = time.monotonic()
            r |= {"flood_rate_per_s": n / (end - start),
                  "flood_decisions_per_s": decisions.rate(start, end),
                  "flood_longest_decision_gap_s": decisions.longest_gap(start, end)}
            r["live_ratio"] = r["flood_decisions_per_s"] / max(r["baseline_decisions_per_s"],
                                                              1e-9)
            sender.wait(query_timeout + 5)
            drained = max((sender.sent[i] + rtt for i, (_, rtt) in sender.results.items()),
                          default=end) - end
            r["probe_after_drain"] = probe(bus, key, payloads[0], query_timeout)
            time.sleep(max(0.0, end + 6.0 - time.monotonic()))
            live_back = next((k / 10 for k in range(50) if decisions.rate(
                end + k / 10, end + k / 10 + 1) >= 0.8 * r["baseline_decisions_per_s"]), None)
            r |= {"drain_s": drained, "live_recovery_s": live_back,
                  "recovery_s": None if live_back is None else max(drained, live_back),
                  "flood": sender.summary(query_timeout),
                  "decisions_per_s_1s_after": decisions.rate(end, end + 1.0),
                  "decisions_per_s_5s_after": decisions.rate(end, end + 5.0)}
            n_cat = ModelParams.load(model / "params.npz").beta.shape[0]
            r["largest_queries"] = _largest(bus, key, world, decisions, n_cat, 30.0)
            r["planner_counters"] = planner_counters(bus)
            token.undeclare()
            decisions.close()
    finally:
        launcher.stop()
    return r
