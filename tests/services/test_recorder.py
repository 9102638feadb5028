"""The recorder service through a real zenoh router on loopback: every publication recorded
once with its original bytes, a clean finish on SIGTERM; killed and restarted, a run that
loses at most the open chunk per kill, keeps every earlier segment untouched, and recovers
into a file the plain `mcap` reader reads."""

from __future__ import annotations

import hashlib
import signal
import time

import pytest
from bus_fixtures import ROBOT, bus_config, saguri_argv
from contract_samples import samples

from shared.bus.zbus import ZenohBus
from shared.contract import encode, keys
from shared.recording import read_run

pytestmark = pytest.mark.integration

PUB = {"RawSensing": keys.raw(ROBOT, "look"), "Features": keys.features(ROBOT, "v"),
       "BeliefMsg": keys.belief(ROBOT), "Decision": keys.decision(ROBOT),
       "EpisodeEvent": keys.episode(ROBOT)}


def start_recorder(start_process, router, path, *sets, bus=None):
    """A recorder process on ``path``, ready; with ``bus``, also matched by its publishers
    (a new subscriber reaches a publishing session asynchronously)."""
    proc = start_process(saguri_argv(
        "run", "recorder", "--connect", router, "--set", f"bus.robot={ROBOT}",
        "--set", f"recorder.path={path}", "--set", "recorder.fetch_models=false",
        "--instance", "rec_test", *(x for s in sets for x in ("--set", s))), "recorder")
    proc.wait_for_output("ready", timeout=30)
    if bus is not None:
        assert not bus.wait_matching(PUB.values(), 30), "recorder never matched"
    return proc


def publish_all(bus, n: int, offset: int = 0) -> list[tuple[str, bytes]]:
    s = samples(robot=ROBOT)
    sent = []
    for i in range(offset, offset + n):
        name = list(PUB)[i % len(PUB)]
        msg = s[name]
        msg.header.seq = i
        payload = encode(msg)
        bus.publish(PUB[name], payload)
        sent.append((PUB[name], payload))
    return sent


def per_key(items) -> dict[str, list[bytes]]:
    """Payloads per key in order (zenoh keeps order per key; priorities reorder across)."""
    out: dict[str, list[bytes]] = {}
    for k, p in items:
        out.setdefault(k, []).append(p)
    return out


def wait_until_recorded(bus, count: int, timeout: float = 10.0) -> None:
    """Poll the recorder's Status heartbeat until it reports ``count`` recorded messages."""
    import queue

    from shared.contract import decode
    from shared.contract import messages as m

    q: queue.Queue = queue.Queue()
    handle = bus.subscribe(keys.status(ROBOT, "recorder"), lambda k, p: q.put(p))
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                st = decode(q.get(timeout=0.5), m.Status)
            except queue.Empty:
                continue
            if st.counters.get("recorded", 0) >= count:
                return
        raise AssertionError(f"recorder did not reach {count} recorded messages")
    finally:
        handle.undeclare()


def test_records_every_publication_and_finishes_on_sigterm(router, start_process, tmp_path):
    path = tmp_path / "run.mcap"
    with ZenohBus.open(bus_config(router)) as bus:
        proc = start_recorder(start_process, router, path, "bus.heartbeat_s=0.2", bus=bus)
        sent = publish_all(bus, 500)
        wait_until_recorded(bus, len(sent))
    assert proc.stop() == 0
    records, reader = read_run(path)
    assert reader.files[0].complete and not reader.truncated
    data = [(r.key, r.payload) for r in records if "/status/" not in r.key]
    assert per_key(data) == per_key(sent)  # every message once, original bytes, in order
    counts = reader.end["counts"]
    for key in PUB.values():
        assert counts[key] == sum(1 for k, _ in sent if k == key)
    status = [r.decode() for r in records if r.key == keys.status(ROBOT, "recorder")]
    assert status and status[-1].service == "recorder"
    assert reader.meta["versions"]["zenoh"] and reader.meta["config"]["bus"]["robot"] == ROBOT
    assert reader.end["reason"] == "finished" and reader.end["dropped"] == 0
    for r in records:
        assert r.publish_time_ns == r.decode().header.stamp_ns
        assert r.sequence == r.decode().header.seq
        assert r.log_time_ns >= r.publish_time_ns - 10**9


def wait_in_run(path, payloads, timeout: float = 30.0) -> None:
    """Poll the run files until every payload is in them (written and handed to the OS)."""
    want = set(payloads)
    deadline = time.monotonic() + timeout
    while True:
        got = {r.payload for r in read_run(path)[0]}
        if want <= got:
            return
        assert time.monotonic() < deadline, f"{len(want - got)} messages never reached {path}"
        time.sleep(0.05)


def test_killed_and_restarted_recorder_loses_at_most_its_open_chunk(
        router, start_process, tmp_path):
    """Three SIGKILLs, each right after a burst smaller than one chunk whose predecessor is
    on disk; a fourth recorder finishes. Loss is confined to the bursts, earlier segments are
    never rewritten, the run recovers into a plain MCAP file."""
    from run_rows import plain_rows, rows

    from shared.recording.recover import recover_run

    path = tmp_path / "faulty.mcap"
    kept, bursts, hashes = [], [], {}
    sets = ("recorder.chunk_kb=64", "recorder.flush_s=0.1", "bus.heartbeat_s=5")
    with ZenohBus.open(bus_config(router)) as bus:
        for n in range(4):
            proc = start_recorder(start_process, router, path, *sets, bus=bus)
            batch = publish_all(bus, 200, offset=400 * n)
            wait_in_run(path, [p for _, p in batch])
            kept += batch
            if n == 3:
                assert proc.stop() == 0
                break
            bursts.append(publish_all(bus, 40, offset=400 * n + 200))  # < 64 KiB
            proc.popen.send_signal(signal.SIGKILL)
            proc.popen.wait(10)
            part = read_run(path)[1].files[-1].path
            hashes[part] = hashlib.sha256(part.read_bytes()).hexdigest()
            deadline = time.monotonic() + 30
            while not bus.wait_matching(PUB.values(), 0):  # the router saw it go
                assert time.monotonic() < deadline, "the killed recorder stayed matched"
                time.sleep(0.02)
    records, reader = read_run(path)
    for part, digest in hashes.items():  # no restart rewrote an earlier segment
        assert hashlib.sha256(part.read_bytes()).hexdigest() == digest
    assert [(s["segment"], s["finished"]) for s in reader.segments] == [
        (0, False), (1, False), (2, False), (3, True)]
    data = [(r.key, r.payload) for r in records if "/status/" not in r.key]
    assert len(set(data)) == len(data)  # nothing twice
    got, sent = set(data), set(kept) | {x for b in bursts for x in b}
    assert got <= sent and set(kept) <= got  # everything before each burst survived
    for burst in bursts:  # and of a burst, each key kept a prefix of what it published
        for key, payloads in per_key(burst).items():
            kept_of_key = [p for p in payloads if (key, p) in got]
            assert kept_of_key == payloads[:len(kept_of_key)]
    out = recover_run(path)
    assert plain_rows(out.out, True) == plain_rows(out.out, False) == rows(records)


def test_a_recorder_killed_after_the_bus_delivered_keeps_all_but_its_open_chunk(
        router, start_process, tmp_path):
    """Only size closes a chunk (flush_s is an hour): what the recorder said it recorded is
    on disk at the kill, but for the open chunk."""
    path, chunk_kb, n = tmp_path / "killed.mcap", 8, 300
    key = keys.features(ROBOT, "v")
    with ZenohBus.open(bus_config(router)) as bus:
        proc = start_recorder(start_process, router, path, f"recorder.chunk_kb={chunk_kb}",
                              "recorder.flush_s=3600", "bus.heartbeat_s=0.2", bus=bus)
        msg, sent = samples(robot=ROBOT)["Features"], []
        for seq in range(n):
            msg.header.seq = seq
            sent.append(encode(msg))
            bus.publish(key, sent[-1])
        wait_until_recorded(bus, n)  # the bus delivered every one of them
        proc.popen.send_signal(signal.SIGKILL)
        proc.popen.wait(10)
    records, reader = read_run(path)
    kept = [r.payload for r in records if r.key == key]
    assert kept == sent[:len(kept)] and reader.truncated  # a prefix, in order, unfinished
    assert len(kept) > 0 and sum(map(len, sent[len(kept):])) <= chunk_kb * 1024
