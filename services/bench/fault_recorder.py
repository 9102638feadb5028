"""Recorder SIGKILLed at random while a steady stream is published: per round one run, one
kill, one restart on the same run id (a new segment), a clean stop, `saguri recover`, then
the plain `mcap` reader on the result. Measures what was lost against the open chunk."""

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


class Stream:
    """Publishes ``rate`` messages/s from a thread (every 10th a 49 KB look, the rest a small
    bag), each with a unique sequence number; remembers when each one was sent."""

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
        self.sent: list[tuple[float, int, int]] = []  # (monotonic time, seq, bytes)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        seq, t_next = 0, time.monotonic()
        while not self._stop.is_set():
            msg = self._look if seq % 10 == 0 else self._bag
            msg.header.seq = seq
            payload = self._encode(msg)
            self.bus.publish(self.keys[msg is self._bag], payload)
            self.sent.append((time.monotonic(), seq, len(payload)))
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
    seg0 = {_seq(x) for x in reader.files[0].records()} - {None}
    sent = [s for s in stream.sent if s[0] < t_kill and seg0 and s[1] >= min(seg0)]
    lost = [s for s in sent if s[1] not in seg0]
    holes = [s for s in lost if s[1] < max(seg0)] if seg0 else []
    n_ours = len(records)
    return {
        "run": run_id, "kill_after_s": round(delay, 2),
        "size_at_kill": size_at_kill, "untouched": _sha(path) == sha_at_kill,
        "segments": [(s["segment"], s["finished"]) for s in reader.segments],
        "recover_rc": recover.returncode, "plain_before_recover": plain_before is not None,
        "plain_read": plain is not None and plain == (n_ours, n_ours), "messages": n_ours,
        "seg0_messages": len(seg0), "lost": len(lost), "holes": len(holes),
        "lost_bytes": sum(s[2] for s in lost),
        "lost_window_s": round(t_kill - min(s[0] for s in lost), 3) if lost else 0.0,
        "truncated": reader.truncations[0] if reader.truncations else ""}


def _seq(record) -> int | None:
    """The stream's sequence number of a record (None for other publishers' messages)."""
    if not record.key.startswith(f"saguri/@v1/{ROBOT}/") or "/status/" in record.key:
        return None
    return record.sequence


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
                      f"({x['lost_bytes']} B, {x['lost_window_s']} s), plain reader "
                      f"{'ok' if x['plain_read'] else 'FAILED'}", flush=True)
        finally:
            stream.stop()
    max_msg = max(s[2] for s in stream.sent)
    chunk = args.chunk_kb * 1024
    window = args.flush_s + TICK_S
    for x in rounds:
        x["within_open_chunk"] = (x["holes"] == 0 and x["lost_bytes"] <= chunk + max_msg
                                  and x["lost_window_s"] <= window + 0.05)
    lost = [x["lost"] for x in rounds]
    return {
        "kills": len(rounds), "rate_msgs_per_s": args.stream_rate, "chunk_bytes": chunk,
        "flush_s": args.flush_s, "max_message_bytes": max_msg,
        "plain_readable_after_recover": sum(x["plain_read"] for x in rounds),
        "plain_readable_before_recover": sum(x["plain_before_recover"] for x in rounds),
        "overwritten": sum(not x["untouched"] for x in rounds),
        "two_segments": sum(x["segments"] == [(0, False), (1, True)] for x in rounds),
        "within_open_chunk": sum(x["within_open_chunk"] for x in rounds),
        "holes": sum(x["holes"] for x in rounds),
        "lost_median": statistics.median(lost) if lost else 0, "lost_max": max(lost, default=0),
        "lost_bytes_max": max((x["lost_bytes"] for x in rounds), default=0),
        "lost_window_s_max": max((x["lost_window_s"] for x in rounds), default=0.0),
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
          f"chunks {k['chunk_bytes'] // 1024} KiB / {k['flush_s']} s): readable by the "
          f"plain mcap reader after saguri recover {k['plain_readable_after_recover']}/"
          f"{k['kills']} (before: {k['plain_readable_before_recover']}/{k['kills']}); "
          f"overwritten {k['overwritten']}; restarted as a second segment "
          f"{k['two_segments']}/{k['kills']}; truncation reported "
          f"{k['truncated_reported']}/{k['kills']}")
    print(f"lost per kill: median {k['lost_median']} max {k['lost_max']} messages (max "
          f"{k['lost_bytes_max']} B, sent within {k['lost_window_s_max']} s before the "
          f"kill), holes {k['holes']}; within the open chunk "
          f"{k['within_open_chunk']}/{k['kills']}")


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
