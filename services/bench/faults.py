"""`saguri bench faults`: faults injected into a running stack, and what they cost.

--fuzz N (the default fault, N = 10,000 when no other is chosen): fuzzed payloads on every key
and query of a running stack.

Starts a real stack on a free loopback port (router, features, inference, planner, sim driver,
recorder, viewer; dataset world, model trained once into a temp dir unless --model is given),
sends N seeded structure-aware payloads (``services.bench.fuzz``) over plain TCP, and over TLS
with the planner's certificate (there the router's ACL lets through only what a planner may
do: decisions, its status, model queries). Then it runs one episode. Prints, per transport:
service exits (the target is 0), replies to every query (error or ok; none unanswered), valid
queries answered ok during the fuzzing, the episode after it, and what each service counted
(``rejected``, ``handler_errors``, ...) and logged (tracebacks).

--recorder-kills N: the recorder SIGKILLed at a random moment in each of N runs of a steady
stream, restarted on the same run id, stopped, `saguri recover`ed (``services.bench.
fault_recorder``): runs the plain `mcap` reader reads, runs overwritten, messages lost per kill:
those still on their way (published within one delivery latency of the kill) and those that were
in the open chunk, checked against what it can hold (<= chunk size, opened <= flush_s + the
loop's tick + the latency before the kill, no message kept after a lost one on its key).
--load N runs N CPU burners beside it (the JSON records N and the load average).

--flood: plan queries at --factor (10) x the planner's capacity beside live episodes for
--seconds (60) (``services.bench.flood``): live decisions against their unflooded rate, every
query answered or refused busy within its timeout, the recovery after.

--planner-kills N: --queries (2000) plan queries at --query-rate (4/s) while the planner is
SIGKILLed N times, with each of --replicas (1 and 2) planner replicas
(``services.bench.planner_kills``): queries answered, refused, lost.

--service-kills N: inference, features and the router killed mid-episode N times each (the
router down --outage-s) on a running stack (``services.bench.service_kills``): episodes
completed with all their observations, time from the service being back to the episode
resuming, publications missing from the recording.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
import time
from pathlib import Path

from services.bench.load import add_load_argument, check_load, cpu_load

HELP = ("fault tolerance: fuzzed payloads on every key and query of a running stack (--fuzz), "
        "recorder kills (--recorder-kills), a query flood (--flood), planner kills "
        "(--planner-kills), service and router kills mid-episode (--service-kills)")
ROBOT = "fuzz_bot"
SERVICES = ("features", "inference", "planner", "simdriver", "recorder", "viewer")
TLS_KINDS = {"decision", "status", "model"}  # what deploy/zenoh/router-tls.json5 lets a
# planner certificate send (its own status only)
DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def add_arguments(p) -> None:
    p.add_argument("--fuzz", type=int, default=None, metavar="N",
                   help="payloads per transport (10000 when no other fault is chosen)")
    p.add_argument("--recorder-kills", type=int, default=0, metavar="N",
                   help="runs whose recorder is SIGKILLed at a random moment (e.g. 50)")
    p.add_argument("--stream-rate", type=float, default=200.0,
                   help="recorder kills: messages/s recorded (every 10th a 49 KB look)")
    p.add_argument("--chunk-kb", type=int, default=64, help="recorder kills: recorder.chunk_kb")
    p.add_argument("--flush-s", type=float, default=0.2, help="recorder kills: recorder.flush_s")
    p.add_argument("--keep", metavar="DIR", help="recorder kills: keep the runs and logs in DIR")
    p.add_argument("--flood", action="store_true",
                   help="plan queries at --factor x the planner's capacity for --seconds")
    p.add_argument("--factor", type=float, default=10.0, help="flood: x the capacity")
    p.add_argument("--seconds", type=float, default=60.0, help="flood: how long")
    p.add_argument("--query-timeout", type=float, default=None,
                   help="seconds each query waits (default: 5 for --flood, 10 for kills)")
    p.add_argument("--planner-kills", type=int, default=0, metavar="N",
                   help="plan queries while the planner is SIGKILLed N times (e.g. 5)")
    p.add_argument("--replicas", default="1,2", help="planner kills: replicas to try, e.g. 1,2")
    p.add_argument("--queries", type=int, default=2000, help="planner kills: queries sent")
    p.add_argument("--query-rate", type=float, default=4.0, help="planner kills: queries/s")
    p.add_argument("--service-kills", type=int, default=0, metavar="N",
                   help="inference, features and the router each killed N times mid-episode "
                        "(e.g. 5)")
    p.add_argument("--outage-s", type=float, default=3.0,
                   help="service kills: seconds the killed router stays down")
    p.add_argument("--transport", choices=("tcp", "tls", "both"), default="both")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=float, default=400.0, help="payloads sent per second")
    p.add_argument("--model", default="", help="model directory (default: train one)")
    p.add_argument("--data", default="", help="experiment-1 data (default: the usual place)")
    p.add_argument("--out", default=None, help="also write the numbers as JSON here")
    add_load_argument(p)


def _tls_cfg(certs: Path, who: str) -> list[str]:
    side = "listen" if who == "router" else "connect"
    return [f"transport/link/tls/root_ca_certificate:{json.dumps(str(certs / 'ca.pem'))}",
            f"transport/link/tls/{side}_certificate:{json.dumps(str(certs / f'{who}.pem'))}",
            f"transport/link/tls/{side}_private_key:{json.dumps(str(certs / f'{who}.key'))}"]


def _spec(tmp: Path, tcp: str, tls: str | None, certs: Path | None, sets: list[str]) -> Path:
    router = ["saguri", "router", "--listen", tcp]
    if tls:
        router += ["--listen", tls, "--set",
                   f"bus.zenoh_config={DEPLOY / 'zenoh' / 'router-tls.json5'}"]
        for item in _tls_cfg(certs, "router"):
            router += ["--cfg", item]
    lines = ["[launch]", f'robot = "{ROBOT}"', f'connect = "{tcp}"', "ready_timeout_s = 120",
             "grace_s = 10", "set = [", *(f"  {json.dumps(s)}," for s in sets), "]",
             "[[process]]", 'name = "router"', 'service = "router"', 'restart = "never"',
             f"command = {json.dumps(router)}"]
    own = {"recorder": ["--set", f"recorder.path={tmp / 'run.mcap'}"],
           "viewer": ["--set", f"viewer.path={tmp / 'run.rrd'}"]}
    for name in SERVICES:
        lines += ["[[process]]", f'name = "{name}"', f'run = "{name}"', 'restart = "never"',
                  f"args = {json.dumps(own.get(name, []))}"]
    path = tmp / "spec.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def stack_sets(model: Path, data: Path, samples: int = 300) -> list[str]:
    return [f"model.dir={model}", f"world.data={data}", 'world.kind="dataset"',
            'episode.objects=["object02"]', "episode.seed=5", "episode.repeat=1",
            'episode.wait_for=["features","inference","planner","recorder","viewer",'
            '"observer"]', f"inference.n_samples={samples}", f"planner.n_samples={samples}",
            "bus.heartbeat_s=0.5"]


def _send(bus, payloads, rate: float, timeout: float) -> dict:
    """Publish or query every payload at ``rate`` per second; what the queries got back."""
    from shared.bus.base import QueryError
    from shared.contract import ContractError, decode
    from shared.contract import messages as m

    out = {"published": 0, "queries": 0, "replies_ok": 0, "replies_error": 0,
           "replies_undecodable": 0, "unanswered": 0, "valid_queries": 0, "valid_queries_ok": 0}
    t0 = time.monotonic()
    for i, p in enumerate(payloads):
        wait = t0 + i / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        if not p.target.query:
            bus.publish(p.target.key, p.data)
            out["published"] += 1
            continue
        out["queries"] += 1
        valid = p.mutation == "valid"
        out["valid_queries"] += valid
        try:
            raw = bus.query(p.target.key, p.data, timeout)[0]
        except QueryError:
            out["unanswered"] += 1
            continue
        reply_type = m.MESSAGE_TYPES[type(p.target.message).__name__.replace("Query", "Reply")]
        try:
            reply = decode(raw, reply_type)
        except ContractError:
            out["replies_undecodable"] += 1
            continue
        out["replies_ok" if reply.ok else "replies_error"] += 1
        out["valid_queries_ok"] += valid and reply.ok
    out["seconds"] = time.monotonic() - t0
    return out


def _statuses(bus, seconds: float = 1.5) -> dict[str, dict]:
    from shared.contract import ContractError, decode, keys
    from shared.contract import messages as m

    got: dict[str, dict] = {}

    def on(key, payload):
        try:
            st = decode(payload, m.Status)
        except ContractError:
            return
        if st.header.source.split("/")[1] == st.service:  # the stack's own, not fuzzed ones
            got[st.service] = dict(st.counters)

    sub = bus.subscribe(keys.status(ROBOT, "*"), on)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not set(SERVICES) <= set(got):
        time.sleep(0.05)
    time.sleep(seconds)  # one more heartbeat each: counters after the last payload
    sub.undeclare()
    return got


def _episode(bus, timeout: float = 120.0) -> dict:
    """Let the sim driver start (it waits for alive/observer/*) and wait for its episode."""
    from shared.contract import ContractError, decode, keys
    from shared.contract import messages as m

    events, decisions = [], []

    def on(key, payload):
        try:
            msg = decode(payload, m.EpisodeEvent if key == keys.episode(ROBOT) else m.Decision)
        except ContractError:
            return
        if msg.header.source.startswith(("simdriver/", "planner/")):
            (events if isinstance(msg, m.EpisodeEvent) else decisions).append(msg)

    subs = [bus.subscribe(keys.episode(ROBOT), on), bus.subscribe(keys.decision(ROBOT), on)]
    token = bus.token(keys.alive(ROBOT, "observer", "fuzz"))
    t0 = time.monotonic()
    try:
        while not any(e.event == "end" for e in events):
            if time.monotonic() - t0 > timeout:
                return {"completed": False, "seconds": timeout}
            time.sleep(0.05)
    finally:
        token.undeclare()
        for s in subs:
            s.undeclare()
    end = next(e for e in events if e.event == "end")
    return {"completed": True, "reason": end.reason, "seconds": time.monotonic() - t0,
            "decisions": [d.action for d in decisions if d.header.episode == end.header.episode]}


def fuzz_stack(tmp: Path, model: Path, data: Path, n: int, seed: int = 0,
               transport: str = "tcp", rate: float = 400.0, query_timeout: float = 10.0) -> dict:
    """Start a stack, fuzz it with ``n`` payloads over ``transport`` (tcp | tls), run one
    episode, stop it; the numbers."""
    from services.bench import fuzz
    from services.launcher import Launcher, load_spec
    from shared.bus.client import request
    from shared.bus.zbus import ZenohBus
    from shared.bus.zconfig import free_loopback_port
    from shared.config import BusConfig
    from shared.contract import keys
    from shared.contract import messages as m

    tmp.mkdir(parents=True, exist_ok=True)
    tcp = f"tcp/127.0.0.1:{free_loopback_port()}"
    tls = certs = None
    if transport == "tls":
        certs = tmp / "certs"
        subprocess.run([str(DEPLOY / "gen-certs.sh"), str(certs)], check=True,
                       capture_output=True)
        tls = f"tls/127.0.0.1:{free_loopback_port()}"
    logs = tmp / "logs"
    logs.mkdir(exist_ok=True)
    launcher = Launcher(load_spec(_spec(tmp, tcp, tls, certs, stack_sets(model, data))),
                        log_dir=logs)
    result: dict = {"transport": transport, "payloads": n, "seed": seed}
    try:
        launcher.start(None)
        local = ZenohBus.open(BusConfig(robot=ROBOT, connect=[tcp]))
        peer = local if tls is None else ZenohBus.open(BusConfig(
            robot=ROBOT, connect=[tls], zenoh_config=str(DEPLOY / "zenoh" / "planner-tls.json5"),
            cfg=_tls_cfg(certs, "planner")))
        try:
            model_msg = request(peer, keys.model(ROBOT), m.ModelQuery(
                header=m.header(ROBOT, fuzz.SOURCE)), m.ModelReply, 30)
            targets = fuzz.targets(ROBOT, model_msg, ["planner"] if tls else list(SERVICES),
                                   TLS_KINDS if tls else None)
            peer.wait_matching([t.key for t in targets if not t.query], 10)
            result["keys"] = sorted(t.key for t in targets)
            result |= _send(peer, fuzz.payloads(targets, n, seed, keys.payload_limits()), rate,
                            query_timeout)
            exits = {r.spec.name: r.popen.poll() for r in launcher.procs}
            result["service_exits"] = sum(code is not None for code in exits.values())
            result["exited"] = sorted(k for k, code in exits.items() if code is not None)
            result["episode_after"] = _episode(local)
            result["status_counters"] = _statuses(local)
        finally:
            if peer is not local:
                peer.close()
            local.close()
    finally:
        launcher.stop()
    result["exit_codes"] = {r.spec.name: r.popen.returncode if r.popen else None
                            for r in launcher.procs}
    result["tracebacks"] = {p.stem: p.read_text(errors="replace").count("Traceback")
                            for p in sorted(logs.glob("*.log"))}
    return result


def _summary(r: dict) -> dict:
    c = r.get("status_counters", {})
    return {k: v for k, v in r.items() if k not in ("status_counters", "keys")} | {
        "rejected": {s: c[s].get("rejected", 0) + c[s].get("queries_rejected", 0) for s in c},
        "handler_errors": {s: c[s].get("handler_errors", 0) + c[s].get("queries_failed", 0)
                           for s in c},
        "inbox_overflow": {s: c[s].get("inbox_overflow", 0) for s in c},
        "n_keys": len(r.get("keys", []))}


def run(args) -> int:
    with cpu_load(check_load(args.load)):
        return _run(args)


def _run(args) -> int:
    out: dict = {}
    if args.recorder_kills:
        from services.bench.fault_recorder import print_kills, run_kills

        out["recorder_kills"] = run_kills(args)
        print_kills(out["recorder_kills"])
    if args.flood or args.planner_kills or args.service_kills:
        out |= _overload(args)
    code, fuzz = 0, args.fuzz if args.fuzz is not None else (0 if out else 10_000)
    if fuzz:
        code, out["fuzz"] = run_fuzz(args, fuzz)
    if args.out:  # fuzz alone: its list of results per transport, as before
        body = out["fuzz"] if list(out) == ["fuzz"] else out
        Path(args.out).write_text(json.dumps(body, indent=2) + "\n")
    return code


def _stack_inputs(args) -> tuple[Path, Path, Path]:
    """A temp dir, the experiment-1 data, and the model (--model, else trained once there)."""
    from shared.data.dataset import default_data_dir

    tmp = Path(tempfile.mkdtemp(prefix="saguri-faults-"))
    data = Path(args.data) if args.data else default_data_dir()
    model = Path(args.model) if args.model else tmp / "model"
    if not args.model:
        from shared.agentconfig import WorldConfig
        from sim.training import train

        train(model, WorldConfig(kind="dataset", data=str(data)), seed=0, iters=60, chains=1,
              progress=False)
    return tmp, data, model


def run_fuzz(args, n: int) -> tuple[int, list[dict]]:
    tmp, data, model = _stack_inputs(args)
    results = []
    for transport in (("tcp", "tls") if args.transport == "both" else (args.transport,)):
        r = fuzz_stack(tmp / transport, model, data, n, args.seed, transport, args.rate)
        results.append(_summary(r))
        print(json.dumps(results[-1], indent=2), flush=True)
    return (0 if all(r["service_exits"] == 0 for r in results) else 1), results


def _overload(args) -> dict:
    """--flood, --service-kills and --planner-kills, each with the load averages before and
    after."""
    from services.bench.flood import flood
    from services.bench.load import load_average
    from services.bench.planner_kills import planner_kills

    tmp, data, model = _stack_inputs(args)
    out: dict = {}

    def measured(run) -> dict:
        before = load_average()
        r = {"load_before": before} | run() | {"load_after": load_average()}
        print(json.dumps(r, indent=2), flush=True)
        return r

    if args.flood:
        out["flood"] = measured(lambda: flood(tmp / "flood", model, data, args.factor,
                                              args.seconds, args.query_timeout or 5.0))
    if args.service_kills:
        from services.bench.service_kills import print_kills, service_kills

        out["service_kills"] = measured(lambda: service_kills(
            tmp / "service-kills", model, data, args.service_kills, args.outage_s))
        print_kills(out["service_kills"])
    if args.planner_kills:
        out["planner_kills"] = [measured(lambda n=n: planner_kills(
            tmp / f"kills{n}", model, data, n, args.queries, args.query_rate,
            args.planner_kills, args.query_timeout or 10.0))
            for n in (int(x) for x in args.replicas.split(","))]
    return out
