"""The recorder on the in-memory bus: a publication is in the writer as soon as the bus has
delivered it (no queue in between), so what a kill costs is the open chunk alone; and no
payload delivered to it raises out of the bus's delivery thread."""

from __future__ import annotations

import shutil

from contract_samples import samples

from services.nodes.recorder.service import Recorder, RecorderConfig
from shared.bus.memory import MemoryBus
from shared.config import load_config
from shared.contract import encode, keys
from shared.recording import read_run

ROBOT = "unit_bot"
CHUNK_KB = 8


def _recorder(tmp_path, *sets) -> Recorder:
    cfg = load_config(RecorderConfig, None, [
        f"bus.robot={ROBOT}", "bus.instance=r0", f"recorder.path={tmp_path / 'run.mcap'}",
        f"recorder.chunk_kb={CHUNK_KB}", "recorder.flush_s=3600",  # only size closes a chunk
        "recorder.fetch_models=false", "recorder.compression=none", *sets])
    rec = Recorder(cfg, MemoryBus())
    rec.setup()
    return rec


def _on_disk(rec: Recorder, tmp_path):
    """The run as a SIGKILL would leave it: the bytes the recorder has handed to the OS."""
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(rec.writer.paths[0], killed)
    return read_run(killed)


def test_everything_the_bus_delivered_is_kept_but_the_open_chunk(tmp_path):
    rec = _recorder(tmp_path)
    msg = samples(robot=ROBOT)["Features"]
    sent = []
    for seq in range(300):  # ~30 chunks of 8 KiB
        msg.header.seq = seq
        sent.append(encode(msg))
        rec.bus.publish(keys.features(ROBOT, "v"), sent[-1])
    records, reader = _on_disk(rec, tmp_path)  # no loop ran: nothing was handled there
    kept = [r.payload for r in records]
    assert kept == sent[:len(kept)] and reader.truncated  # a prefix, in order, file unfinished
    open_chunk = sent[len(kept):]
    assert sum(map(len, open_chunk)) <= CHUNK_KB * 1024
    assert len(kept) >= 300 - (CHUNK_KB * 1024) // min(map(len, sent))
    rec.teardown()
    records, reader = read_run(tmp_path / "run.mcap")
    assert [r.payload for r in records] == sent and reader.end["reason"] == "finished"


NESTED = b"\x81\xa1a" * 10000 + b"\xc0"  # 30 KB of maps in maps: a RecursionError once
OVER = bytes(40 * 1024 + 1)  # over the status limit the test sets


def test_no_payload_raises_out_of_the_delivery_thread(tmp_path):
    rec = _recorder(tmp_path, "bus.max_payload_kb={status = 40}")
    good = encode(samples(robot=ROBOT)["EpisodeEvent"])
    bad = [(keys.episode(ROBOT), NESTED), (keys.belief(ROBOT), b"\xc1"),
           (keys.status(ROBOT, "x"), NESTED), (keys.decision(ROBOT), b"\xdd\xff\xff\xff\xff"),
           (keys.status(ROBOT, "x"), OVER), ("saguri/@v1/off/contract", NESTED)]
    for key, payload in [*bad, (keys.episode(ROBOT), good)]:
        rec.bus.publish(key, payload)  # the delivery thread: would raise here
    c = rec.counters
    assert c["rejected.too_large"] == 1 and c["handler_errors"] == 0  # OVER
    assert c["recorded"] == len(bad) - 1 + 1 and rec.writer.undecodable == len(bad) - 1
    rec.teardown()
    records, _ = read_run(tmp_path / "run.mcap")
    assert [r.payload for r in records] == [p for k, p in bad if p is not OVER] + [good]


def test_each_model_id_seen_is_noted_once_from_valid_messages_only(tmp_path):
    import msgspec

    rec = _recorder(tmp_path, "recorder.fetch_models=true")
    other = samples(robot=ROBOT)["Decision"]
    other.model_id = "m456"
    off_contract = msgspec.msgpack.encode({"model_id": "m789", "junk": 1})  # not fetched
    s = samples(robot=ROBOT)
    for key, payload in [(keys.decision(ROBOT), encode(s["Decision"])),
                         (keys.belief(ROBOT), encode(s["BeliefMsg"])),
                         (keys.decision(ROBOT), encode(other)),
                         (keys.belief(ROBOT), off_contract)]:
        rec.bus.publish(key, payload)
    assert sorted(rec._models) == ["m123", "m456"] and s["Decision"].model_id == "m123"
    assert rec.counters["recorded"] == 4
    rec.teardown()
