"""`saguri bench record`: recorder throughput on loopback, replay rate, and the overhead of
recording on the live loop's decision latency (target <= 5 %)."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from shared.bus.zconfig import free_loopback_port

HELP = "recorder msgs/s and MB/s on loopback, replay rate, recording overhead on decisions"
ROBOT = "bench_rec"


def add_arguments(p) -> None:
    p.add_argument("--messages", type=int, default=20000, help="messages of the throughput run")
    p.add_argument("--image-every", type=int, default=10,
                   help="every n-th message is a 4 x 64x64 RGB look (49 KB), the rest small")
    p.add_argument("--objects", type=int, default=10, help="episodes per loop measurement")
    p.add_argument("--rounds", type=int, default=3, help="loop runs with and without recorder")
    p.add_argument("--samples", type=int, default=300, help="posterior samples of the loop")
    p.add_argument("--model", default="", help="model dir for the loop (default: train one)")
    p.add_argument("--skip-loop", action="store_true", help="only throughput and replay")
    p.add_argument("--out", default=None, help="also write the numbers as JSON here")


class _Procs:
    def __init__(self, log_dir: Path):
        self.log_dir, self.procs = log_dir, []

    def start(self, name: str, *args: str) -> subprocess.Popen:
        fh = open(self.log_dir / f"{name}.log", "wb")
        p = subprocess.Popen([sys.executable, "-m", "services.cli", *args], stdout=fh,
                             stderr=subprocess.STDOUT, start_new_session=True,
                             env={**os.environ, "SAGURI_LOG": "WARNING"})
        self.procs.append(p)
        return p

    def stop(self, p: subprocess.Popen) -> None:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def close(self) -> None:
        for p in reversed(self.procs):
            self.stop(p)


def _wait_alive(bus, services, timeout=120.0) -> None:
    from shared.contract import keys

    deadline = time.monotonic() + timeout
    for s in services:
        while not bus.alive(keys.alive(ROBOT, s, "*"), timeout=0.5):
            if time.monotonic() > deadline:
                raise RuntimeError(f"{s} did not become ready")
            time.sleep(0.1)


def _messages(n: int, image_every: int) -> list[tuple[str, bytes]]:
    from shared.contract import encode, keys
    from shared.contract import messages as m

    h = lambda i: m.header(ROBOT, "bench/p0", 1, i, i)  # noqa: E731
    small = m.Features(header=h(0), object_id="object01", action="grasp", modality="h",
                       counts=np.arange(50))
    look = m.RawSensing(header=h(0), object_id="object01", action="look", modality="v",
                        duration_s=2.0, data={"images": np.random.default_rng(0).integers(
                            0, 256, (4, 64, 64, 3), dtype=np.uint8)})  # incompressible
    out = []
    for i in range(n):
        msg = look if image_every and i % image_every == 0 else small
        msg.header.seq = i
        key = keys.raw(ROBOT, "look") if msg is look else keys.features(ROBOT, "h")
        out.append((key, encode(msg)))
    return out


def throughput(procs: _Procs, endpoint: str, tmp: Path, n: int, image_every: int) -> dict:
    from shared.config import BusConfig
    from shared.contract import decode, keys
    from shared.contract import messages as m
    from shared.recording import RunReader, RunWriter

    msgs = _messages(n, image_every)
    mb = sum(len(p) for _, p in msgs) / 1e6
    t = time.perf_counter()  # the writer alone (no bus): the ceiling
    with RunWriter(tmp / "direct.mcap") as w:
        for k, p in msgs:
            w.write(k, p)
    direct_s = time.perf_counter() - t
    path = tmp / "bench.mcap"
    rec = procs.start("recorder", "run", "recorder", "--connect", endpoint, "--set",
                      f"bus.robot={ROBOT}", "--set", f"recorder.path={path}", "--set",
                      "bus.heartbeat_s=0.05", "--set", "recorder.fetch_models=false")
    from shared.bus.zbus import ZenohBus

    with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
        _wait_alive(bus, ["recorder"])
        time.sleep(0.5)
        done = []
        bus.subscribe(keys.status(ROBOT, "recorder"), lambda k, p: done.append(
            (time.perf_counter(), decode(p, m.Status).counters.get("recorded", 0))))
        t0 = time.perf_counter()
        for k, p in msgs:
            bus.publish(k, p)
        t_pub = time.perf_counter() - t0
        while not done or done[-1][1] < n:
            time.sleep(0.01)
        t_rec = next(t for t, c in done if c >= n) - t0
        procs.stop(rec)
        t = time.perf_counter()
        reader = RunReader(path)
        n_read = sum(1 for _ in reader.records())
        read_s = time.perf_counter() - t
        from services.replay.publish import publish_run

        out = publish_run(bus, reader.records(), speed=0, progress=False)
    return {"messages": n, "payload_mb": round(mb, 2), "file_mb": round(
        path.stat().st_size / 1e6, 2), "recorded_msgs_per_s": round(n / t_rec),
        "recorded_mb_per_s": round(mb / t_rec, 1), "publish_s": round(t_pub, 3),
        "writer_only_msgs_per_s": round(n / direct_s), "writer_only_mb_per_s":
        round(mb / direct_s, 1), "read_msgs_per_s": round(n_read / read_s),
        "replay_bus_msgs_per_s": round(out["sent"] / out["seconds"])}


def _loop_once(procs: _Procs, endpoint: str, sets: list[str], record: bool, tmp: Path,
               n_objects: int) -> list[float]:
    """Decision latency (ms) of each step: raw publication -> decision received."""
    import queue

    from shared.bus.zbus import ZenohBus
    from shared.config import BusConfig
    from shared.contract import decode, keys
    from shared.contract import messages as m

    flags = ["--connect", endpoint, "--set", f"bus.robot={ROBOT}"]
    for s in sets:
        flags += ["--set", s]
    names = ["features", "inference", "planner"] + (["recorder"] if record else [])
    started = [procs.start(s, "run", s, *flags, *(["--set", f"recorder.path={tmp}/loop.mcap"]
                                                   if s == "recorder" else []))
               for s in names]
    q: queue.Queue = queue.Queue()
    with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
        bus.subscribe(keys.robot_all(ROBOT), lambda k, p: q.put((time.time_ns(), k, p)))
        _wait_alive(bus, names)
        sim = procs.start("simdriver", "run", "simdriver", *flags, "--set",
                          "episode.wait_for=" + json.dumps(names))
        raw_t: dict[tuple[int, int], int] = {}
        lat, ends = [], 0
        while ends < n_objects:
            t, k, p = q.get(timeout=120)
            kind = keys.parse(k).kind
            if kind == "raw":
                h = decode(p, m.RawSensing).header
                raw_t.setdefault((h.episode, h.step), h.stamp_ns)
            elif kind == "decision":
                d = decode(p, m.Decision)
                t_raw = raw_t.get((d.header.episode, d.header.step - 1))
                if t_raw is not None:
                    lat.append((t - t_raw) / 1e6)
            elif kind == "episode" and decode(p, m.EpisodeEvent).event == "end":
                ends += 1
        for p in [sim, *started]:
            procs.stop(p)
    return lat


def run(args) -> int:
    from shared.agentconfig import WorldConfig
    from shared.data.dataset import default_data_dir

    result: dict = {}
    with tempfile.TemporaryDirectory(prefix="saguri-bench-") as d:
        tmp = Path(d)
        procs = _Procs(tmp)
        endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        try:
            router = procs.start("router", "router", "--listen", endpoint, "--set",
                                 f"bus.robot={ROBOT}")
            time.sleep(1.0)
            result["throughput"] = throughput(procs, endpoint, tmp, args.messages,
                                              args.image_every)
            if not args.skip_loop:
                model = Path(args.model) if args.model else tmp / "model"
                if not args.model:
                    from sim.training import train

                    train(model, WorldConfig(kind="dataset"), seed=0, iters=60, chains=1,
                          progress=False)
                objects = [f"object{i:02d}" for i in range(1, args.objects + 1)]
                sets = [f"model.dir={model}", f"world.data={default_data_dir()}",
                        "episode.objects=" + json.dumps(objects),
                        f"inference.n_samples={args.samples}"]
                lat = {"without": [], "with": []}
                for r in range(args.rounds):
                    for rec in ((False, True) if r % 2 == 0 else (True, False)):
                        lat["with" if rec else "without"] += _loop_once(
                            procs, endpoint, sets, rec, tmp, len(objects))
                med = {k: statistics.median(v) for k, v in lat.items()}
                result["loop"] = {
                    "decisions": {k: len(v) for k, v in lat.items()},
                    "median_ms": {k: round(v, 2) for k, v in med.items()},
                    "p90_ms": {k: round(float(np.percentile(v, 90)), 2) for k, v in lat.items()},
                    "overhead_pct": round(100 * (med["with"] / med["without"] - 1), 1)}
            procs.stop(router)
        finally:
            procs.close()
    t = result["throughput"]
    print(f"recorder on loopback: {t['recorded_msgs_per_s']} msgs/s, "
          f"{t['recorded_mb_per_s']} MB/s ({t['messages']} msgs, {t['payload_mb']} MB -> "
          f"{t['file_mb']} MB file); writer alone {t['writer_only_msgs_per_s']} msgs/s, "
          f"{t['writer_only_mb_per_s']} MB/s")
    print(f"replay: read {t['read_msgs_per_s']} msgs/s (CRC-checked), bus re-publication at "
          f"--speed 0 {t['replay_bus_msgs_per_s']} msgs/s")
    if "loop" in result:
        lp = result["loop"]
        print(f"decision latency (raw -> decision), median without / with recorder: "
              f"{lp['median_ms']['without']} / {lp['median_ms']['with']} ms "
              f"(p90 {lp['p90_ms']['without']} / {lp['p90_ms']['with']} ms), overhead "
              f"{lp['overhead_pct']} % (target <= 5 %); {lp['decisions']} decisions")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return 0
