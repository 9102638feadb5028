"""``recover_run``: a run (every part and segment, finished or cut short by a killed recorder)
-> one finished, indexed MCAP file that any MCAP reader reads, like ``mcap recover``.

Every record the checking reader accepts is copied with its original bytes, times and
sequence, with the models attached to any part and the run metadata of the first part; the
end record says where the sources were cut (``truncated``), their segments and that the file
was recovered. A corrupt record (a complete record failing its CRC) is refused, unless
``salvage``: then each source file is kept up to it and the rest of that file is dropped.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from shared.recording import format as f
from shared.recording.reader import RunReader
from shared.recording.writer import RunWriter


@dataclass
class Recovered:
    out: Path
    messages: int = 0
    sources: list[str] = field(default_factory=list)
    segments: list[dict] = field(default_factory=list)
    truncated: list[str] = field(default_factory=list)  # where the sources stopped short
    corrupt: list[str] = field(default_factory=list)  # salvaged files: where the damage was
    models: list[str] = field(default_factory=list)


def default_output(run: str | Path) -> Path:
    """``runs/RUN.mcap`` -> ``runs/RUN.recovered.mcap`` (not a part name: read on its own)."""
    first = f.run_parts(run)[0]
    return first.with_name(f"{first.stem}.recovered{first.suffix}")


def recover_run(run: str | Path, out: str | Path | None = None, overwrite: bool = False,
                salvage: bool = False, compression: str = "zstd",
                chunk_bytes: int = 1 << 20) -> Recovered:
    reader = RunReader(run)
    out = Path(out) if out else default_output(run)
    if out.resolve() in {x.path.resolve() for x in reader.files}:
        raise f.RunFileError(f"{out} is a file of the run itself; give another --out")
    if out.exists() and not overwrite:
        raise f.RunFileError(f"{out} exists (pass --force to replace it)")
    result = Recovered(out, sources=[x.path.name for x in reader.files])
    meta = {k: v for k, v in reader.meta.items() if k not in ("part", "segment")}
    meta |= {"recovered_from": result.sources, "recovered_ns": time.time_ns()}
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    seeds: dict[str, int] = {}
    try:
        with RunWriter(tmp, meta, chunk_bytes=chunk_bytes, compression=compression) as w:
            for x in reader.files:
                try:
                    for rec in x.records():
                        w.write(rec.key, rec.payload, rec.log_time_ns, rec.publish_time_ns,
                                rec.sequence)
                        result.messages += 1
                        if rec.message_type == "EpisodeEvent" and (
                                got := f.episode_seed(rec.payload)):
                            seeds[str(got[0])] = got[1]
                except f.RunFileError as e:
                    if not salvage:
                        raise
                    result.corrupt.append(str(e))
                seeds |= {str(k): v for k, v in ((x.end or {}).get("seeds") or {}).items()}
                for mid, payload in x.models.items():
                    info = {k: v for k, v in x.model_info.get(mid, {}).items()
                            if k != "model_id"}
                    w.add_model(mid, payload, info)
            result.segments, result.truncated = reader.segments, reader.truncations
            result.models = sorted(w.models)
            w.close({"reason": "recovered", "sources": result.sources,
                     "segments": result.segments, "truncated": result.truncated,
                     "corrupt": result.corrupt, "seeds": seeds})
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return result

