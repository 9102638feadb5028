"""Runs that survive their recorder: a restarted writer adds a segment and never truncates,
an unfinished file says so, and `saguri recover` turns a cut run into one finished, indexed
MCAP file that the plain `mcap` reader reads record for record."""

from __future__ import annotations

import hashlib
import random

import pytest
from contract_samples import samples
from mcap.reader import make_reader
from run_rows import plain_rows, rows
from test_recording import KEYS, traffic

from services.cli.main import main as saguri
from shared.contract import encode
from shared.recording import RunFileError, RunReader, RunWriter, read_run
from shared.recording.recover import default_output, recover_run


def sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def killed_run(path, items, run_id="r1", model=False, **kw):
    """What a killed recorder leaves: everything flushed, no summary, no footer."""
    w = RunWriter(path, {"run_id": run_id, "seed": 5}, chunk_bytes=4096, **kw)
    if model:
        w.add_model("m123", encode(samples()["ModelReply"]), {"n_categories": 2})
    for key, payload, t in items:
        w.write(key, payload, t)
    w.flush()
    return w  # never closed: the process "died" here


def test_a_restarted_writer_adds_a_segment_and_never_truncates(tmp_path):
    items = traffic(300)
    path = tmp_path / "run.mcap"
    killed_run(path, items[:200])
    before = sha(path)
    with RunWriter(path, {"run_id": "r1"}, chunk_bytes=4096) as w:
        for key, payload, t in items[200:]:
            w.write(key, payload, t)
    assert sha(path) == before  # the first segment is untouched
    assert [p.name for p in w.paths] == ["run.1.mcap"]
    records, reader = read_run(path)
    assert [(r.key, r.payload, r.log_time_ns) for r in records] == items
    assert [(s["segment"], s["finished"], s["reason"]) for s in reader.segments] == [
        (0, False, "unfinished"), (1, True, "finished")]
    assert "run.mcap: truncated" in reader.truncated and "run.1.mcap" not in reader.truncated
    assert reader.meta["run_id"] == "r1" and reader.files[1].meta["segment"] == 1


def test_a_third_writer_after_rotation_continues_after_the_last_part(tmp_path):
    items = traffic(600)
    path = tmp_path / "run.mcap"
    killed_run(path, items[:400], rotate_bytes=20_000)
    n_parts = len(RunReader(path).files)
    assert n_parts >= 2
    with RunWriter(path, {"run_id": "r1"}) as w:
        for key, payload, t in items[400:]:
            w.write(key, payload, t)
    reader = RunReader(path)
    assert len(reader.files) == n_parts + 1 and w.paths[0].name == f"run.{n_parts}.mcap"
    assert [r.payload for r in reader.records()] == [p for _, p, _ in items]
    assert [s["segment"] for s in reader.segments] == [0, 1]


def test_another_runs_file_or_a_foreign_file_is_refused_not_touched(tmp_path):
    path = tmp_path / "run.mcap"
    killed_run(path, traffic(20), run_id="first")
    before = sha(path)
    with pytest.raises(RunFileError, match="holds run 'first', not 'second'"):
        RunWriter(path, {"run_id": "second"})
    assert sha(path) == before and not (tmp_path / "run.1.mcap").exists()
    (tmp_path / "notes.mcap").write_text("not a run\n")
    with pytest.raises(RunFileError, match="not an MCAP file"):
        RunWriter(tmp_path / "notes.mcap", {"run_id": "x"})
    assert (tmp_path / "notes.mcap").read_text() == "not a run\n"


def test_a_writer_killed_before_its_header_leaves_an_empty_part_that_is_skipped(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"")  # killed between creating the file and writing its magic
    items = traffic(30)
    with RunWriter(path, {"run_id": "r1"}) as w:
        for key, payload, t in items:
            w.write(key, payload, t)
    assert w.paths == [tmp_path / "run.1.mcap"] and path.read_bytes() == b""
    records, reader = read_run(path)
    assert [r.payload for r in records] == [p for _, p, _ in items]
    assert "run.mcap is not an MCAP file" in reader.truncated


def test_an_unfinished_file_says_so_on_open_and_after_reading(tmp_path):
    items = traffic(120)
    path = tmp_path / "run.mcap"
    killed_run(path, items)
    reader = RunReader(path)
    assert "unfinished" in reader.truncated  # known before any record is read
    records = reader.read_all()
    assert [(r.key, r.payload, r.log_time_ns) for r in records] == items
    assert reader.truncated.startswith("run.mcap: truncated after byte ")
    assert "everything in it is intact" in reader.truncated and reader.end is None


@pytest.mark.parametrize("seeking", [True, False])
def test_recover_writes_what_the_plain_mcap_reader_reads(tmp_path, seeking):
    items = traffic(500)
    path = tmp_path / "run.mcap"
    killed_run(path, items[:300], model=True)
    data = path.read_bytes()
    cut = len(data) - 1500  # and the kill fell inside a chunk being written
    path.write_bytes(data[:cut])
    with RunWriter(path, {"run_id": "r1"}, chunk_bytes=4096) as w:  # the restarted recorder
        for key, payload, t in items[300:]:
            w.write(key, payload, t)
    ours, reader = read_run(path)
    assert "truncated at byte" in reader.truncated and 200 < len(ours) < 500
    got = recover_run(path)
    assert got.out == default_output(path) == tmp_path / "run.recovered.mcap"
    assert got.messages == len(ours) and got.models == ["m123"]
    assert plain_rows(got.out, seeking) == rows(ours)
    with open(got.out, "rb") as fh:
        plain = make_reader(fh, validate_crcs=True)
        summary = plain.get_summary()
        assert summary.statistics.message_count == len(ours)
        assert len(summary.chunk_indexes) >= 1 and summary.statistics.channel_count == len(KEYS)
        assert [a.name for a in plain.iter_attachments()] == ["model/m123.msgpack"]
        names = [md.name for md in plain.iter_metadata()]
    assert names == ["saguri.run", "saguri.model", "saguri.run_end"]
    rec, rec_reader = read_run(got.out)
    assert rows(rec) == rows(ours) and rec_reader.files[0].complete and not rec_reader.truncated
    end = rec_reader.end
    assert end["reason"] == "recovered" and end["sources"] == ["run.mcap", "run.1.mcap"]
    assert "run.mcap: truncated at byte" in end["truncated"][0]
    assert rec_reader.meta["run_id"] == "r1" and rec_reader.models["m123"]


def test_recover_refuses_to_overwrite_and_refuses_corruption_unless_salvaging(tmp_path):
    items = traffic(400)
    path = tmp_path / "run.mcap"
    killed_run(path, items)
    with pytest.raises(RunFileError, match="file of the run itself"):
        recover_run(path, path)
    out = recover_run(path).out
    with pytest.raises(RunFileError, match="exists"):
        recover_run(path)
    assert recover_run(path, overwrite=True).messages == 400
    data = bytearray(path.read_bytes())
    rng = random.Random(1)
    ours = rows(read_run(path)[0])
    flipped = 0
    for _ in range(40):
        bad = bytearray(data)
        bad[rng.randrange(len(data) // 2, len(data) - 200)] ^= 0x10
        path.write_bytes(bad)
        try:
            read_run(path)
        except RunFileError:
            flipped += 1
            with pytest.raises(RunFileError, match="corrupt"):
                recover_run(path, out, overwrite=True)
            got = recover_run(path, out, overwrite=True, salvage=True)
            assert got.corrupt and 0 < got.messages < 400
            assert plain_rows(out, True) == ours[:got.messages]  # a prefix, never altered
    assert flipped > 10


def test_saguri_recover_command(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    killed_run(path, traffic(50))
    assert saguri(["recover", str(path)]) == 0
    out = capsys.readouterr().out
    assert "recovered 50 messages from 1 file(s)" in out and "unfinished" in out
    assert saguri(["recover", str(path)]) == 2
    assert "exists (pass --force" in capsys.readouterr().err
    assert saguri(["recover", str(tmp_path / "missing.mcap")]) == 2
    assert "not found" in capsys.readouterr().err
