"""Run files: writer/reader roundtrip, schemas and channels, metadata, rotation, truncated
tails, bit flips and foreign files."""

from __future__ import annotations

import json
import random

import msgspec
import pytest
from contract_samples import equal, samples
from mcap.writer import Writer

from shared.contract import encode, keys
from shared.recording import RunFileError, RunReader, RunWriter, read_run, run_parts
from shared.recording import format as f

R = "test_bot"
KEYS = {"RawSensing": keys.raw(R, "look"), "Features": keys.features(R, "v"),
        "BeliefMsg": keys.belief(R), "Decision": keys.decision(R),
        "EpisodeEvent": keys.episode(R), "Status": keys.status(R, "planner")}


def traffic(n: int) -> list[tuple[str, bytes, int]]:
    s = samples()
    out = []
    t = 1_700_000_000_000_000_000
    for i in range(n):
        name = list(KEYS)[i % len(KEYS)]
        msg = s[name]
        msg.header.seq = i
        msg.header.stamp_ns = t + i * 1000 - 7
        out.append((KEYS[name], encode(msg), t + i * 1000))
    return out


def write_run(path, items, **kw):
    with RunWriter(path, {"run_id": "r1", "config": {"a": 1}, "seed": 5}, **kw) as w:
        for key, payload, t in items:
            w.write(key, payload, t)
    return path


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    items = traffic(600)
    path = write_run(tmp_path_factory.mktemp("run") / "run.mcap", items, chunk_bytes=4096)
    return path, items


def test_roundtrip_keeps_bytes_times_and_headers(run_file):
    path, items = run_file
    records, reader = read_run(path)
    assert reader.files[0].complete and not reader.truncated
    assert [(r.key, r.payload, r.log_time_ns) for r in records] == items
    s = samples()
    for r, (_, _, t) in zip(records, items, strict=True):
        msg = r.decode()
        assert r.publish_time_ns == t - 7 == msg.header.stamp_ns
        assert r.sequence == msg.header.seq
        assert type(msg).__name__ == r.message_type
        assert equal(msg.header.robot, s[r.message_type].header.robot)
    assert reader.meta["run_id"] == "r1" and reader.meta["config"] == {"a": 1}
    assert reader.end["reason"] == "finished"
    assert reader.end["counts"] == {k: 100 for k in KEYS.values()}


def test_one_channel_per_key_with_msgpack_and_json_schema(run_file):
    from mcap.reader import make_reader

    path, _ = run_file
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == set(KEYS.values())
    assert summary.statistics.message_count == 600
    assert summary.statistics.chunk_count > 10  # small chunks
    for name, key in KEYS.items():
        ch = topics[key]
        assert ch.message_encoding == "msgpack"
        schema = summary.schemas[ch.schema_id]
        assert schema.name == f"saguri.v1.{name}" and schema.encoding == "jsonschema"
        doc = json.loads(schema.data)
        assert name in doc["$defs"] and "header" in doc["$defs"][name]["properties"]


def test_key_filter_and_off_contract_key(tmp_path):
    items = traffic(12) + [("saguri/@v1/test_bot/custom_thing", b"\x01\x02", 2 * 10**18)]
    records, _ = read_run(write_run(tmp_path / "r.mcap", items))
    assert records[-1].message_type is None and records[-1].sequence == 0
    with pytest.raises(RunFileError, match="no contract message type"):
        records[-1].decode()
    only = RunReader(tmp_path / "r.mcap").read_all([keys.raw(R, "*"), keys.decision(R)])
    assert {r.key for r in only} == {KEYS["RawSensing"], KEYS["Decision"]}


def test_receive_times_made_non_decreasing(tmp_path):
    items = traffic(3)
    items[1] = (items[1][0], items[1][1], items[0][2] - 50)  # the clock stepped back
    records, reader = read_run(write_run(tmp_path / "r.mcap", items))
    assert [r.log_time_ns for r in records] == [items[0][2], items[0][2], items[2][2]]
    assert reader.end["clock_steps"] == 1


def test_rotation_by_size(tmp_path):
    items = traffic(900)
    path = write_run(tmp_path / "big.mcap", items, chunk_bytes=2048, rotate_bytes=40_000)
    parts = run_parts(path)
    assert len(parts) >= 3 and parts[1].name == "big.1.mcap"
    reader = RunReader(parts[1])  # any part opens the whole run
    assert [r.payload for r in reader.records()] == [p for _, p, _ in items]
    assert [x.meta["part"] for x in reader.files] == list(range(len(parts)))
    assert reader.files[0].end["reason"] == "rotated" and reader.end["reason"] == "finished"


def test_truncated_tail_returns_the_intact_prefix(run_file, tmp_path):
    path, items = run_file
    data = path.read_bytes()
    rng = random.Random(3)
    cuts = sorted(rng.sample(range(200, len(data) - 1), 25)) + [len(data) - 1]
    seen_partial = 0
    for cut in cuts:
        p = tmp_path / "cut.mcap"
        p.write_bytes(data[:cut])
        records, reader = read_run(p)
        assert "truncated" in reader.truncated
        assert [(r.key, r.payload, r.log_time_ns) for r in records] == items[:len(records)]
        seen_partial += 0 < len(records) < len(items)
    assert seen_partial > 10
    p.write_bytes(data[: len(data) * 3 // 4])
    records, _ = read_run(p)
    assert len(records) > 600 * 3 // 4 - 60  # lost at most about one 4 KiB chunk


def test_bit_flips_are_never_accepted_as_data(run_file, tmp_path):
    path, items = run_file
    data = bytearray(path.read_bytes())
    original = [(k, p, t) for k, p, t in items]
    rng = random.Random(7)
    positions = rng.sample(range(len(data)), 150)
    for complete in (True, False):
        base = data if complete else data[: len(data) * 2 // 3]
        for pos in positions:
            if pos >= len(base):
                continue
            flipped = bytearray(base)
            flipped[pos] ^= 1 << rng.randrange(8)
            p = tmp_path / "flip.mcap"
            p.write_bytes(flipped)
            try:
                records, reader = read_run(p)
            except RunFileError:
                continue
            got = [(r.key, r.payload, r.log_time_ns) for r in records]
            assert not complete, f"flip at {pos} of a finished file went unnoticed"
            assert got == original[: len(got)], f"flip at {pos} altered the data"


def test_foreign_and_broken_files_are_rejected(tmp_path):
    (tmp_path / "text.mcap").write_text("hello, not a run\n" * 10)
    with pytest.raises(RunFileError, match="not an MCAP file"):
        RunReader(tmp_path / "text.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RunFileError, match="not an MCAP file"):
        RunReader(tmp_path / "empty.mcap")
    with pytest.raises(RunFileError, match="not found"):
        RunReader(tmp_path / "missing.mcap")
    with open(tmp_path / "ros.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("std_msgs/String", "ros2msg", b"string data")
        cid = w.register_channel("/chatter", "cdr", sid)
        w.add_message(cid, 1, b"\x00\x01", 1)
        w.finish()
    with pytest.raises(RunFileError, match="another tool"):
        list(RunReader(tmp_path / "ros.mcap").records())
    data = (tmp_path / "ros.mcap").read_bytes()
    (tmp_path / "ros_cut.mcap").write_bytes(data[:40])
    with pytest.raises(RunFileError, match="another tool"):
        RunReader(tmp_path / "ros_cut.mcap")


def test_metadata_crc_and_model_attachment(tmp_path):
    s = samples()
    with RunWriter(tmp_path / "m.mcap", {"run_id": "x"}) as w:
        w.add_model("m123", encode(s["ModelReply"]), {"sha256": "ab", "n_categories": 2})
        w.write(KEYS["Decision"], encode(s["Decision"]), 10)
    reader = RunReader(tmp_path / "m.mcap")
    list(reader.records())
    assert reader.models["m123"] == encode(s["ModelReply"])
    assert reader.files[0].model_info["m123"]["n_categories"] == 2
    entries = f.pack_meta({"a": 1, "b": "x"})
    assert f.unpack_meta("t", entries) == {"a": 1, "b": "x"}
    with pytest.raises(RunFileError, match="crc32"):
        f.unpack_meta("t", {**entries, "a": "2"})


def test_writer_rejects_bad_settings(tmp_path):
    with pytest.raises(ValueError, match="compression"):
        RunWriter(tmp_path / "x.mcap", compression="gzip")
    with pytest.raises(ValueError, match="chunk_bytes"):
        RunWriter(tmp_path / "y.mcap", chunk_bytes=10)


def test_header_peek_matches_full_decode():
    for msg in samples().values():
        hdr = f.peek_header(encode(msg))
        assert msgspec.structs.asdict(hdr) == msgspec.structs.asdict(msg.header)
    assert f.peek_header(b"\xc1garbage") is None
