"""The recorder service through a real zenoh router on loopback: every publication recorded
once with its original bytes, a clean finish on SIGTERM, a readable file after SIGKILL."""

from __future__ import annotations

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


def start_recorder(start_process, router, path, *sets):
    proc = start_process(saguri_argv(
        "run", "recorder", "--connect", router, "--set", f"bus.robot={ROBOT}",
        "--set", f"recorder.path={path}", "--set", "recorder.fetch_models=false",
        "--instance", "rec_test", *(x for s in sets for x in ("--set", s))), "recorder")
    proc.wait_for_output("ready", timeout=30)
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
    proc = start_recorder(start_process, router, path, "bus.heartbeat_s=0.2")
    with ZenohBus.open(bus_config(router)) as bus:
        time.sleep(0.3)  # let the subscription reach the router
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


def test_sigkill_leaves_a_readable_file_missing_at_most_the_open_chunk(
        router, start_process, tmp_path):
    path = tmp_path / "killed.mcap"
    proc = start_recorder(start_process, router, path, "recorder.flush_s=0.1",
                          "recorder.chunk_kb=8", "bus.heartbeat_s=0.2")
    with ZenohBus.open(bus_config(router)) as bus:
        time.sleep(0.3)
        first = publish_all(bus, 300)
        wait_until_recorded(bus, len(first))
        time.sleep(0.5)  # > flush_s: the first batch is in closed chunks
        second = publish_all(bus, 300, offset=300)
        proc.popen.send_signal(signal.SIGKILL)
        proc.popen.wait(10)
    records, reader = read_run(path)
    assert not reader.files[0].complete
    assert reader.truncated == "" or "truncated" in reader.truncated
    data = [(r.key, r.payload) for r in records if "/status/" not in r.key]
    assert per_key(data[: len(first)]) == per_key(first)  # all flushed before the kill
    got, want = per_key(data), per_key(first + second)
    for key, payloads in got.items():  # and nothing else but a prefix of each key's stream
        assert payloads == want[key][: len(payloads)]
    assert reader.end is None
