"""`saguri bench faults --service-kills N`: inference, features and the router killed
mid-episode, N times each, on a running stack, and what it cost the episodes.

The bench runs the router itself (so it can kill it and start it again on the same port) and
launches features, inference, planner, recorder and sim driver (dataset world, one episode after
the other; the launcher restarts a killed service). Each round waits for an episode's start
event and SIGKILLs the target at once; a router then stays down ``--outage-s`` (3) before it is
started again. Per round:

- back: the killed service's liveliness token seen again by the bench's client (the router:
  a new session to it opens);
- resumed_after_s: from back to the episode's first decision received after it (target
  <= 3 s); None when the episode needed nothing more of the service (it did not stall);
- the episode's end: ended by a decision (not ``abnormal``), and complete in the recording:
  every step's observation with its features, a decision after every step, the last belief
  observing every modality performed.

Then the recording as a whole: publications missing from it, counted per (key, publisher) from
the header sequence numbers (a restarted publisher starts again at 0), and where they fell
(inside a router round or not). Target: nothing missing for router outages <= 5 s.
"""

from __future__ import annotations

import os
import signal
import statistics
import threading
import time
from collections import defaultdict
from pathlib import Path

from services.bench.flood import spec_file

ROBOT = "kills_bot"
KINDS = ("inference", "features", "router")
SERVICES = ("features", "inference", "planner", "recorder", "simdriver")


class Watch:
    """What the bench's client sees: episode events, decisions (receive times) and tokens."""

    def __init__(self, bus):
        from shared.contract import ContractError, decode, keys
        from shared.contract import messages as m

        self.lock = threading.Lock()
        self.events: list[tuple[float, m.EpisodeEvent]] = []
        self.decisions: list[tuple[float, m.Decision]] = []
        self.tokens: list[tuple[float, str, bool]] = []

        def on(kind, cls):
            def handle(key, payload):
                try:
                    msg = decode(payload, cls)
                except ContractError:
                    return
                with self.lock:
                    getattr(self, kind).append((time.monotonic(), msg))
            return handle

        def on_alive(key, alive):
            with self.lock:
                self.tokens.append((time.monotonic(), key.split("/")[-2], alive))

        self.handles = [bus.subscribe(keys.episode(ROBOT), on("events", m.EpisodeEvent)),
                        bus.subscribe(keys.decision(ROBOT), on("decisions", m.Decision)),
                        bus.watch_alive(keys.alive(ROBOT, "**"), on_alive)]

    def wait(self, what, timeout: float, say: str):
        """Until ``what()`` (called under the lock) is not None; its value."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                got = what()
            if got is not None:
                return got
            if time.monotonic() > deadline:
                raise RuntimeError(f"service kills: no {say} within {timeout:g} s")
            time.sleep(0.005)

    def start_after(self, t: float):
        return next((ev for at, ev in self.events if at >= t and ev.event == "start"), None)

    def end_of(self, episode: int):
        return next((ev for _, ev in self.events
                     if ev.event == "end" and ev.header.episode == episode), None)

    def token_after(self, service: str, alive: bool, t: float):
        return next((at for at, s, a in self.tokens if at >= t and s == service and a == alive),
                    None)

    def decision_after(self, episode: int, t: float):
        return next((at for at, d in self.decisions if at >= t and d.header.episode == episode),
                    None)


def _kill_service(launcher, name: str) -> None:
    proc = next(r for r in launcher.procs if r.spec.name == name)
    os.kill(proc.popen.pid, signal.SIGKILL)


def one_round(kind: str, watch: Watch, launcher, router, outage_s: float) -> dict:
    """Kill ``kind`` at the next episode's start; when it was back, the episode resumed and
    ended. ``router``: [process, start()] (a killed router is replaced in it)."""
    from services.bench.fault_recorder import wait_router

    t0 = time.monotonic()
    start = watch.wait(lambda: watch.start_after(t0), 120, "episode start")
    e = start.header.episode
    t_kill, wall_kill = time.monotonic(), time.time_ns()
    if kind == "router":
        router[0].send_signal(signal.SIGKILL)
        router[0].wait()
        time.sleep(outage_s)  # the fault itself: the router stays down this long
        router[0] = router[1]()
        wait_router(launcher.spec.connect, ROBOT)
        t_back = time.monotonic()
    else:
        _kill_service(launcher, kind)
        t_gone = watch.wait(lambda: watch.token_after(kind, False, t_kill), 30,
                            f"{kind} token to vanish")
        t_back = watch.wait(lambda: watch.token_after(kind, True, t_gone), 120,
                            f"{kind} token back")
    end = watch.wait(lambda: watch.end_of(e), 120, f"end of episode {e}")
    with watch.lock:
        resumed = watch.decision_after(e, t_back)
        resumes = sum(ev.event == "resume" and ev.header.episode == e
                      for _, ev in watch.events)
    return {"kind": kind, "episode": e, "object_id": start.object_id,
            "down_s": round(t_back - t_kill, 3),
            "resumed_after_s": None if resumed is None else round(resumed - t_back, 3),
            "resume_events": resumes, "end": end.reason, "abnormal": end.abnormal,
            "wall_ns": [wall_kill, time.time_ns()]}


def episode_complete(ep) -> bool:
    """A recorded episode ended by a decision with every observation: a raw and its features
    for each step 0..S, a decision for each step 1..S+1 (the last one ended it), a belief of
    step S observing every modality performed."""
    if ep.end is None or ep.end.abnormal or not ep.raws:
        return False
    steps = {r.header.step for r in ep.raws}
    last = max(steps)
    mods = {r.modality for r in ep.raws}
    belief = ep.beliefs.get(last)
    return (steps == set(range(last + 1)) and set(ep.decisions) == set(range(1, last + 2))
            and ep.end.header.step == last + 1
            and all(r.modality in ep.features.get(r.header.step, {}) for r in ep.raws)
            and belief is not None and set(belief.belief.observed) == mods)


def missing_publications(records) -> list[tuple[str, str, int, int]]:
    """(key, publisher, receive time ns, how many) of each hole in a publisher's sequence
    numbers on a key (status heartbeats are thinned by the recorder: not counted)."""
    from shared.contract import ContractError

    last: dict[tuple[str, str], int] = {}
    holes = []
    for r in records:
        if r.message_type in (None, "Status") or "/served/" in r.key:
            continue
        try:
            source = r.decode().header.source
        except ContractError:
            continue
        k = (r.key, source)
        prev = last.get(k)
        if prev is not None and r.sequence > prev + 1:
            holes.append((r.key, source, r.log_time_ns, r.sequence - prev - 1))
        last[k] = r.sequence  # lower than before: a restarted publisher counts again
    return holes


def check_recording(path: Path, rounds: list[dict]) -> dict:
    from services.replay.run import load_episodes
    from shared.recording import read_run

    records, reader = read_run(path)
    episodes, bad = load_episodes(records, reader.gaps)
    for r in rounds:
        ep = episodes.get(r["episode"])
        r["complete_in_recording"] = ep is not None and episode_complete(ep)
    holes = missing_publications(records)
    windows = [r["wall_ns"] for r in rounds if r["kind"] == "router"]
    in_router = [h for h in holes if any(a <= h[2] <= b for a, b in windows)]
    by_key: dict[str, int] = defaultdict(int)
    for key, _, _, n in holes:
        by_key[key.split("/", 3)[-1]] += n
    abnormal: dict[str, int] = defaultdict(int)
    for ep in episodes.values():
        if ep.end is not None and ep.end.abnormal:  # "interrupted": the stack's stop
            abnormal[ep.end.abnormal] += 1
    return {"episodes": len(episodes), "abnormal": dict(abnormal),
        "complete": sum(episode_complete(ep) for ep in episodes.values()),
        "undecodable": bad, "missing": sum(h[3] for h in holes),
        "missing_in_router_rounds": sum(h[3] for h in in_router),
        "missing_by_key": dict(by_key), "truncated": reader.truncated}


def summary(rounds: list[dict], kind: str) -> dict:
    rs = [r for r in rounds if r["kind"] == kind]
    resumed = [r["resumed_after_s"] for r in rs if r["resumed_after_s"] is not None]
    return {"kills": len(rs),
            "completed_with_all_observations": sum(
                not r["abnormal"] and r.get("complete_in_recording", False) for r in rs),
            "abnormal": sum(bool(r["abnormal"]) for r in rs),
            "stalled": len(resumed), "resumed_after_s_median": (
                round(statistics.median(resumed), 3) if resumed else None),
            "resumed_after_s_max": max(resumed, default=None),
            "within_3s": sum(x <= 3.0 for x in resumed),
            "down_s_median": round(statistics.median(r["down_s"] for r in rs), 3) if rs
            else None}


def service_kills(tmp: Path, model: Path, data: Path, n: int, outage_s: float = 3.0,
                  samples: int = 300) -> dict:
    from services.bench.fault_recorder import wait_router
    from services.bench.flood import stack_sets
    from services.bench.record import _Procs
    from services.launcher import Launcher, load_spec
    from shared.bus.zbus import ZenohBus
    from shared.bus.zconfig import free_loopback_port
    from shared.config import BusConfig
    from shared.contract import keys

    tmp.mkdir(parents=True, exist_ok=True)
    logs = tmp / "logs"
    logs.mkdir(exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    run = tmp / "run.mcap"
    procs = _Procs(logs)
    n_router = [0]

    def start_router():
        n_router[0] += 1
        return procs.start(f"router-{n_router[0]}", "router", "--listen", endpoint, "--set",
                           f"bus.robot={ROBOT}")

    sets = stack_sets(model, data, samples) + [
        'episode.wait_for=["features","inference","planner","recorder","observer"]']
    spec = spec_file(tmp / "kills.toml", endpoint, sets, list(SERVICES), "on-failure", ROBOT,
                     router=False, args={"recorder": ["--set", f"recorder.path={run}"]},
                     backoff_s=(0.2, 1.0))
    router = [start_router(), start_router]
    stop = threading.Event()
    rounds: list[dict] = []
    launcher = None
    try:
        wait_router(endpoint, ROBOT)
        launcher = Launcher(load_spec(spec), log_dir=logs)
        launcher.start(None)
        threading.Thread(target=launcher.supervise, args=(stop,), daemon=True).start()
        with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
            watch = Watch(bus)
            token = bus.token(keys.alive(ROBOT, "observer", "bench"))
            for i in range(n):
                for kind in KINDS:
                    rounds.append(one_round(kind, watch, launcher, router, outage_s))
                    r = rounds[-1]
                    print(f"  {kind} kill {i + 1}: episode {r['episode']} down "
                          f"{r['down_s']:.2f} s, resumed {r['resumed_after_s']} s after it "
                          f"was back, ended {r['end']}"
                          + (f" ABNORMAL ({r['abnormal']})" if r["abnormal"] else ""),
                          flush=True)
            token.undeclare()
    finally:
        stop.set()
        if launcher is not None:
            launcher.stop()
        procs.close()
    recording = check_recording(run, rounds)
    return {"kills_per_kind": n, "outage_s": outage_s, "samples": samples,
            "by_kind": {k: summary(rounds, k) for k in KINDS}, "recording": recording,
            "restarts": {r.spec.name: len(r.history) for r in launcher.procs},
            "rounds": rounds}


def print_kills(r: dict) -> None:
    for kind, s in r["by_kind"].items():
        print(f"{kind} killed {s['kills']}x mid-episode: completed with all observations "
              f"{s['completed_with_all_observations']}/{s['kills']}, abnormal {s['abnormal']}; "
              f"stalled {s['stalled']}, resumed after it was back: median "
              f"{s['resumed_after_s_median']} s, max {s['resumed_after_s_max']} s "
              f"(<= 3 s: {s['within_3s']}/{s['stalled']}); down median {s['down_s_median']} s")
    rec = r["recording"]
    print(f"recording: {rec['episodes']} episodes, {rec['complete']} complete, "
          f"{rec['abnormal']} abnormal; publications missing {rec['missing']} (in router "
          f"rounds, outage {r['outage_s']:g} s: {rec['missing_in_router_rounds']})"
          + (f" by key {rec['missing_by_key']}" if rec["missing_by_key"] else ""))
