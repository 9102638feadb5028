"""Recorder SIGKILLed at random while a steady stream is published: per round one run, one
kill, one restart on the same run id (a new segment), a clean stop, `saguri recover`, then
the plain `mcap` reader on the result. Measures what was lost against the open chunk.

Lost: a stream message published before the kill (after the first one the killed recorder
kept) that is not in its segment. The recorder writes each message as the bus delivers it, so
a lost message was either in the open chunk (delivered, not yet closed into the file) or still
on its way: published less than one delivery latency before the kill (the largest receive
time - publish time among the kept messages published in the last ``RECENT_S`` before the
kill, so a slow moment elsewhere in the round excuses nothing). On its way includes what the
transport held for a recorder still busy with the previous message: the stricter count
(``all_lost_within_open_chunk``) takes every lost message as delivered. What was in the open
chunk is checked against what an open chunk can hold: at most ``chunk_bytes``, its first
message received less than ``flush_s`` (+ the loop's tick, which closes an idle chunk) before
the kill, and nothing kept after a lost message on the same key (a hole is never the open chunk;
keys are compared one by one: zenoh orders per key, priorities reorder across keys)."""

from __future__ import annotations

import hashlib
import random
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROBOT = "bench_faults"
TICK_S = 0.05  # the recorder's loop period: an open chunk is closed at most this late
RECENT_S = 0.5  # the delivery latency at the kill: from the messages published this shortly before


class Stream:
    """Publishes ``rate`` messages/s from a thread (every 10th a 49 KB look, the rest a small
    bag), each with a unique sequence number and its publish time in the header (``stamp_ns``,
    so a recorded message tells its delivery latency); remembers when each one was sent."""

    def __init__(self, bus, rate: float):
        from shared.contract import encode, keys
        from shared.contract import messages as m

        self.bus, self.period = bus, 1.0 / rate
        self.keys = [keys.raw(ROBOT, "look"), keys.features(ROBOT, "h")]
        self._look = m.RawSensing(header=m.header(ROBOT, "bench/stream", 1, 0), object_id="o1",
                                  action="look", modality="v", duration_s=2.0,
                                  data={"images": np.random.default_rng(0).integers(
                                      0, 256, (4, 64, 64, 3), dtype=np.uint8)})
        self._bag = m.Features(header=m.header(ROBOT, "bench/stream", 1, 0), object_id="o1",
                               action="grasp", modality="h", counts=np.arange(50))
        self._encode = encode
        self.sent: list[tuple[float, int, int, int]] = []  # (monotonic time, seq, bytes, key)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        seq, t_next = 0, time.monotonic()
        while not self._stop.is_set():
            msg = self._look if seq % 10 == 0 else self._bag
            msg.header.seq = seq
            msg.header.stamp_ns = time.time_ns()
            payload = self._encode(msg)
            self.bus.publish(self.keys[msg is self._bag], payload)  # then it counts as sent
            self.sent.append((time.monotonic(), seq, len(payload), int(msg is self._bag)))
            seq += 1
            t_next += self.period
            self._stop.wait(max(0.0, t_next - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _wait_recorder(bus, keys_, up: bool, timeout: float = 120.0) -> None:
    """Until the stream's keys are (up) or are no longer (not up) matched by a subscriber."""
    deadline = time.monotonic() + timeout
    while bool(bus.wait_matching(keys_, 0)) == up:
        if time.monotonic() > deadline:
            raise RuntimeError(f"recorder did not {'come up' if up else 'go away'}")
        time.sleep(0.01)


def _plain_count(path: Path) -> tuple[int, int] | None:
    """Messages the `mcap` package's seeking and streaming readers read (CRCs checked), or
    None if either fails."""
    from mcap.reader import NonSeekingReader, make_reader

    try:
        with open(path, "rb") as fh:
            seeking = sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages())
        with open(path, "rb") as fh:
            stream = sum(1 for _ in NonSeekingReader(fh, validate_crcs=True).iter_messages())
    except Exception:  # any failure of the third-party reader counts as "not readable"
        return None
    return seeking, stream


def one_round(procs, bus, stream: Stream, endpoint: str, tmp: Path, r: int, rng: random.Random,
              chunk_kb: int, flush_s: float) -> dict:
    from shared.recording import read_run

    run_id = f"kills{r:03d}"
    path = tmp / f"{run_id}.mcap"
    flags = ["run", "recorder", "--connect", endpoint, "--set", f"bus.robot={ROBOT}",
             "--set", f"recorder.dir={tmp}", "--set", f"recorder.run_id={run_id}",
             "--set", f"recorder.chunk_kb={chunk_kb}", "--set", f"recorder.flush_s={flush_s}",
             "--set", "recorder.fetch_models=false", "--set", "bus.heartbeat_s=1"]
    rec = procs.start(f"recorder-{r}", *flags)
    _wait_recorder(bus, stream.keys, up=True)
    t_up = time.monotonic()
    delay = rng.uniform(0.3, 2.0)  # the fault: a kill at a random moment
    time.sleep(delay)
    t_kill = time.monotonic()
    rec.send_signal(signal.SIGKILL)
    rec.wait()
    size_at_kill, sha_at_kill = path.stat().st_size, _sha(path)
    plain_before = _plain_count(path)
    _wait_recorder(bus, stream.keys, up=False)
    rec2 = procs.start(f"recorder-{r}b", *flags)
    _wait_recorder(bus, stream.keys, up=True)
    time.sleep(rng.uniform(0.3, 1.0))
    procs.stop(rec2)
    recover = subprocess.run([sys.executable, "-m", "services.cli", "recover", str(path)],
                             capture_output=True, text=True)
    out = tmp / f"{run_id}.recovered.mcap"
    plain = _plain_count(out) if recover.returncode == 0 else None
    records, reader = read_run(path)
    kept = {x.sequence: (x.log_time_ns - x.publish_time_ns) / 1e9
            for x in reader.files[0].records() if x.key in stream.keys}
    n_ours = len(records)
    return {
        "run": run_id, "kill_after_s": round(delay, 2),
        "size_at_kill": size_at_kill, "untouched": _sha(path) == sha_at_kill,
        "segments": [(s["segment"], s["finished"]) for s in reader.segments],
        "recover_rc": recover.returncode, "plain_before_recover": plain_before is not None,
        "plain_read": plain is not None and plain == (n_ours, n_ours), "messages": n_ours,
        "seg0_messages": len(kept),
        **losses(stream.sent, t_up, t_kill, kept, chunk_kb * 1024, flush_s),
        "truncated": reader.truncations[0] if reader.truncations else ""}


def losses(sent: list[tuple[float, int, int, int]], t_up: float, t_kill: float,
           kept: dict[int, float], chunk_bytes: int, flush_s: float) -> dict:
    """What a kill at ``t_kill`` lost of the stream (``sent``: (time published, seq, bytes,
    key)), given the messages the killed recorder kept (``kept``: seq -> delivery latency in
    s), and whether it was no more than the open chunk (module docstring)."""
    first = min(kept) if kept else next((x[1] for x in sent if x[0] >= t_up), None)
    window = [x for x in sent if x[0] < t_kill and first is not None and x[1] >= first]
    lost = [x for x in window if x[1] not in kept]
    last_kept: dict[int, int] = {}
    for x in window:
        if x[1] in kept:
            last_kept[x[3]] = max(last_kept.get(x[3], -1), x[1])
    holes = [x for x in lost if x[1] < last_kept.get(x[3], -1)]
    recent = [kept[x[1]] for x in window if x[1] in kept and x[0] >= t_kill - RECENT_S]
    latency = max(recent or kept.values(), default=0.0)
    in_flight = [x for x in lost if x[0] > t_kill - latency and x not in holes]
    open_chunk = [x for x in lost if x not in in_flight and x not in holes]
    open_bytes = sum(x[2] for x in open_chunk)
    open_age = t_kill - min(x[0] for x in open_chunk) if open_chunk else 0.0
    lats = sorted(kept.values())
    return {
        "lost": len(lost), "holes": len(holes), "lost_bytes": sum(x[2] for x in lost),
        "lost_window_s": round(t_kill - min(x[0] for x in lost), 3) if lost else 0.0,
        "in_flight": len(in_flight), "open_chunk": len(open_chunk),
        "open_chunk_bytes": open_bytes, "open_chunk_age_s": round(open_age, 3),
        "latency_ms": {"median": round(1e3 * lats[len(lats) // 2], 1) if lats else None,
                       "max": round(1e3 * max(lats, default=0.0), 1),
                       "at_kill": round(1e3 * latency, 1)},
        "within_open_chunk": not holes and open_bytes <= chunk_bytes
        and open_age <= flush_s + TICK_S + latency,
        # stricter: as if every lost message had reached the recorder (none on its way)
        "all_lost_within_open_chunk": not holes and sum(x[2] for x in lost) <= chunk_bytes
        and (t_kill - min(x[0] for x in lost) if lost else 0.0) <= flush_s + TICK_S}


def recorder_kills(args, procs, endpoint: str, tmp: Path) -> dict:
    from shared.bus.zbus import ZenohBus
    from shared.config import BusConfig

    rng = random.Random(args.seed)
    rounds = []
    with ZenohBus.open(BusConfig(robot=ROBOT, connect=[endpoint])) as bus:
        stream = Stream(bus, args.stream_rate)
        stream.start()
        try:
            for r in range(args.recorder_kills):
                rounds.append(one_round(procs, bus, stream, endpoint, tmp, r, rng,
                                        args.chunk_kb, args.flush_s))
                x = rounds[-1]
                print(f"  {x['run']}: killed after {x['kill_after_s']} s, lost {x['lost']} "
                      f"({x['lost_bytes']} B, {x['lost_window_s']} s; open chunk "
                      f"{x['open_chunk']}, on the way {x['in_flight']}, holes {x['holes']}), "
                      f"plain reader "
                      f"{'ok' if x['plain_read'] else 'FAILED'}", flush=True)
        finally:
            stream.stop()
    max_msg = max(s[2] for s in stream.sent)
    chunk = args.chunk_kb * 1024
    lost = [x["lost"] for x in rounds]
    from services.bench.load import load_average

    return {
        "kills": len(rounds), "load": args.load, "load_average": load_average(),
        "rate_msgs_per_s": args.stream_rate, "chunk_bytes": chunk,
        "flush_s": args.flush_s, "max_message_bytes": max_msg,
        "plain_readable_after_recover": sum(x["plain_read"] for x in rounds),
        "plain_readable_before_recover": sum(x["plain_before_recover"] for x in rounds),
        "overwritten": sum(not x["untouched"] for x in rounds),
        "two_segments": sum(x["segments"] == [(0, False), (1, True)] for x in rounds),
        "within_open_chunk": sum(x["within_open_chunk"] for x in rounds),
        "all_lost_within_open_chunk": sum(x["all_lost_within_open_chunk"] for x in rounds),
        "holes": sum(x["holes"] for x in rounds),
        "lost_median": statistics.median(lost) if lost else 0, "lost_max": max(lost, default=0),
        "lost_bytes_max": max((x["lost_bytes"] for x in rounds), default=0),
        "lost_window_s_max": max((x["lost_window_s"] for x in rounds), default=0.0),
        "in_flight_max": max((x["in_flight"] for x in rounds), default=0),
        "open_chunk_max": max((x["open_chunk"] for x in rounds), default=0),
        "open_chunk_bytes_max": max((x["open_chunk_bytes"] for x in rounds), default=0),
        "open_chunk_age_s_max": max((x["open_chunk_age_s"] for x in rounds), default=0.0),
        "latency_ms_max": max((x["latency_ms"]["max"] for x in rounds), default=0.0),
        "latency_at_kill_ms_max": max((x["latency_ms"]["at_kill"] for x in rounds),
                                      default=0.0),
        "truncated_reported": sum(bool(x["truncated"]) for x in rounds),
        "rounds": rounds}


def wait_router(endpoint: str, robot: str, timeout: float = 60.0) -> None:
    """Until a client session to ``endpoint`` opens."""
    from shared.bus.base import QueryError
    from shared.bus.zbus import ZenohBus
    from shared.config import BusConfig

    deadline = time.monotonic() + timeout
    while True:
        try:
            ZenohBus.open(BusConfig(robot=robot, connect=[endpoint])).close()
            return
        except QueryError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def print_kills(k: dict) -> None:
    print(f"recorder SIGKILLed {k['kills']} times at random ({k['rate_msgs_per_s']:g} msgs/s, "
          f"chunks {k['chunk_bytes'] // 1024} KiB / {k['flush_s']} s; --load {k['load']}, "
          f"load average {k['load_average']} at the end): readable by the "
          f"plain mcap reader after saguri recover {k['plain_readable_after_recover']}/"
          f"{k['kills']} (before: {k['plain_readable_before_recover']}/{k['kills']}); "
          f"overwritten {k['overwritten']}; restarted as a second segment "
          f"{k['two_segments']}/{k['kills']}; truncation reported "
          f"{k['truncated_reported']}/{k['kills']}")
    print(f"lost per kill: median {k['lost_median']} max {k['lost_max']} messages (max "
          f"{k['lost_bytes_max']} B, sent within {k['lost_window_s_max']} s before the "
          f"kill), holes {k['holes']}; within the open chunk "
          f"{k['within_open_chunk']}/{k['kills']}")
    print(f"of which in the open chunk: max {k['open_chunk_max']} messages, "
          f"{k['open_chunk_bytes_max']} B (chunk {k['chunk_bytes']} B), opened "
          f"{k['open_chunk_age_s_max']} s before the kill (flush_s {k['flush_s']} + tick "
          f"{TICK_S} + latency); still on the way: max {k['in_flight_max']} (delivery "
          f"latency in the {RECENT_S} s before a kill max {k['latency_at_kill_ms_max']} ms, "
          f"in a whole round {k['latency_ms_max']} ms); counting every lost message as in the "
          f"open chunk: {k['all_lost_within_open_chunk']}/{k['kills']} within it")


def run_kills(args) -> dict:
    """``--recorder-kills N``: a router, the stream and N rounds; the numbers."""
    import tempfile

    from services.bench.record import _Procs
    from shared.bus.zconfig import free_loopback_port

    with tempfile.TemporaryDirectory(prefix="saguri-kills-") as d:
        tmp = Path(args.keep) / "recorder-kills" if args.keep else Path(d)
        tmp.mkdir(parents=True, exist_ok=True)
        procs = _Procs(tmp)
        endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        try:
            procs.start("router", "router", "--listen", endpoint, "--set", f"bus.robot={ROBOT}")
            wait_router(endpoint, ROBOT)
            return recorder_kills(args, procs, endpoint, tmp)
        finally:
            procs.close()
