"""`saguri bench faults --planner-kills N`: plan queries at a steady rate while the planner is
SIGKILLed N times, with 1 and with 2 replicas.

Starts a router and ``--replicas`` planners (model from the file; the launcher restarts a killed
one with its backoff) on a free loopback port. A client sends ``--queries`` plan queries at
``--query-rate`` per second, each in its own thread as ``saguri plan`` does (``request`` with
``retry``: while no planner answers it asks again within its timeout, ``--query-timeout``).
The N kills are spread evenly over the run, each aimed at the replica that answered last (the
one zenoh routes the queries to). Per query: answered ok, refused with an error (its code), or
failed with the client's error after its timeout. Targets: with 2 replicas none lost (every
query answered ok); with 1 replica every query answered or failed with a clear error, none
later than its timeout.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

from services.bench.flood import ROBOT, plan_payloads, spec_file


def _names(replicas: int) -> list[str]:
    return ["planner"] + [f"planner_{chr(ord('a') + i)}" for i in range(1, replicas)]


def planner_kills(tmp: Path, model: Path, data: Path, replicas: int, queries: int = 2000,
                  rate: float = 4.0, kills: int = 5, timeout: float = 10.0) -> dict:
    from services.launcher import Launcher, load_spec
    from shared.bus.base import QueryError
    from shared.bus.client import request
    from shared.bus.zbus import ZenohBus
    from shared.bus.zconfig import free_loopback_port
    from shared.config import BusConfig
    from shared.contract import decode, keys
    from shared.contract import messages as m
    from shared.data.dataset import load_dataset
    from sim.dataset_world import DatasetWorld

    tmp.mkdir(parents=True, exist_ok=True)
    (tmp / "logs").mkdir(exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    names = _names(replicas)
    launcher = Launcher(load_spec(spec_file(tmp / "kills.toml", endpoint,
                                            [f"model.dir={model}"], names, "on-failure")),
                        log_dir=tmp / "logs")
    world = DatasetWorld(load_dataset(data), "test")
    payloads = [decode(p, m.PlanQuery) for p in plan_payloads(world, 64, None)]
    results: dict[int, tuple[str, float, str, float]] = {}  # what, seconds, detail, sent
    last_source = [""]
    lock = threading.Lock()

    def ask(i: int, bus) -> None:
        t0 = time.monotonic()
        try:
            reply = request(bus, keys.plan(ROBOT), payloads[i % 64], m.PlanReply, timeout,
                            retry=True)
            what, detail = "ok", reply.header.source
            last_source[0] = reply.header.source
        except QueryError as e:
            what, detail = e.code, str(e)
        with lock:
            results[i] = (what, time.monotonic() - t0, detail, t0)

    stop = threading.Event()
    supervisor = threading.Thread(target=launcher.supervise, args=(stop,), daemon=True)
    killed: list[dict] = []
    r: dict = {"replicas": replicas, "queries": queries, "rate_per_s": rate, "kills": kills,
               "query_timeout_s": timeout}
    try:
        launcher.start(None)
        supervisor.start()
        with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
            threads = []
            kill_at = [int(queries * (k + 0.5) / kills) for k in range(kills)]
            start = time.monotonic()
            for i in range(queries):
                wait = start + i / rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                if i in kill_at:
                    killed.append(_kill(launcher, last_source[0], i, start))
                t = threading.Thread(target=ask, args=(i, bus))
                t.start()
                threads.append(t)
            for t in threads:
                t.join(timeout + 5)
            r["seconds"] = time.monotonic() - start
    finally:
        stop.set()
        launcher.stop()
    done = list(results.values())
    outcomes = _count(what for what, *_ in done)
    for k in killed:  # until a query sent after the kill was answered ok
        answered = [t0 + rtt for what, rtt, _, t0 in done
                    if what == "ok" and t0 - start >= k.get("at_s", 0.0)]
        k["answered_again_after_s"] = (min(answered) - start - k["at_s"] if answered
                                       and "at_s" in k else None)
    r |= {"outcomes": outcomes, "lost": queries - outcomes.get("ok", 0),
          "unfinished": queries - len(done),
          "after_timeout": sum(rtt > timeout + 0.5 for _, rtt, _, _ in done),
          "slowest_s": max((rtt for _, rtt, _, _ in done), default=None),
          "answered_by": _count(d for what, _, d, _ in done if what == "ok"),
          "error_messages": sorted({d for what, _, d, _ in done if what != "ok"})[:5],
          "killed": killed, "restarts": {x.spec.name: len(x.history) for x in launcher.procs}}
    return r


def _count(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return out


def _kill(launcher, source: str, i: int, start: float) -> dict:
    """SIGKILL the planner that answered last (else the first running one)."""
    instance = source.split("/")[-1]
    running = [x for x in launcher.procs if x.spec.service == "planner" and x.popen is not None
               and x.popen.poll() is None]
    target = next((x for x in running if x.spec.name == instance), running[0] if running
                  else None)
    if target is None:
        return {"before_query": i, "killed": None}
    os.kill(target.popen.pid, signal.SIGKILL)
    return {"before_query": i, "killed": target.spec.name, "at_s": time.monotonic() - start}
