"""``saguri info RUN.mcap``: what a run file holds, like ``ros2 bag info``.

``run_info`` reads every record once (every CRC checked by ``RunReader``) and returns a
JSON-ready summary: files, duration, channels (key, message type, schema, count, rate, bytes),
the run's metadata, the attached models, and per episode the object, the actions in order and
how the episode ended. ``format_info`` renders it as text.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

from shared.contract import ContractError
from shared.recording import RunReader
from shared.recording import format as f


def _channel(key: str, rec) -> dict:
    return {"key": key, "message": rec.message_type or "", "count": 0, "bytes": 0,
            "schema": f.SCHEMA_PREFIX + rec.message_type if rec.message_type else "",
            "first_ns": rec.log_time_ns, "last_ns": rec.log_time_ns}


def _episode(n: int) -> dict:
    return {"episode": n, "object_id": "", "label": None, "seed": None, "initial": [],
            "actions": [], "end": None, "abnormal": "", "unobserved": [], "resumes": 0,
            "decisions": 0, "start_ns": None, "end_ns": None}


def run_info(path: str | Path) -> dict:
    reader = RunReader(path)
    channels: dict[str, dict] = {}
    episodes: dict[int, dict] = {}
    undecodable = 0
    first = last = None
    for rec in reader.records():
        ch = channels.get(rec.key) or channels.setdefault(rec.key, _channel(rec.key, rec))
        ch["count"] += 1
        ch["bytes"] += len(rec.payload)
        ch["last_ns"] = rec.log_time_ns
        first = rec.log_time_ns if first is None else first
        last = rec.log_time_ns
        if rec.message_type not in ("EpisodeEvent", "Decision"):
            continue
        try:
            msg = rec.decode()
        except (ContractError, f.RunFileError):
            undecodable += 1
            continue
        ep = episodes.setdefault(msg.header.episode, _episode(msg.header.episode))
        if rec.message_type == "Decision":
            ep["decisions"] += 1
            if msg.action is not None:
                ep["actions"].append(msg.action)
            else:
                ep["stop"] = msg.reason or "stop"
        elif msg.event == "start":
            ep.update(object_id=msg.object_id, label=msg.label, seed=msg.seed,
                      initial=list(msg.initial), start_ns=rec.log_time_ns)
        elif msg.event == "resume":
            ep["resumes"] += 1
        else:
            ep.update(end=msg.reason or "end", end_ns=rec.log_time_ns, abnormal=msg.abnormal,
                      unobserved=list(msg.unobserved))
    for ch in channels.values():
        span = (ch["last_ns"] - ch["first_ns"]) / 1e9
        ch["rate_hz"] = round((ch["count"] - 1) / span, 3) if span > 0 else None
    for ep in episodes.values():
        if ep["end"] is None:
            ep["end"] = "not ended in the recording"
        ep["duration_s"] = (round((ep["end_ns"] - ep["start_ns"]) / 1e9, 3)
                            if ep["start_ns"] and ep["end_ns"] else None)
    end = reader.end or {}
    return {
        "files": [{"path": str(x.path), "bytes": x.size, "finished": x.complete}
                  for x in reader.files],
        "truncated": reader.truncated, "run_id": reader.meta.get("run_id", ""),
        "robot": reader.meta.get("robot", ""),
        "start": _iso(first), "end": _iso(last),
        "duration_s": round((last - first) / 1e9, 3) if first is not None else 0.0,
        "messages": sum(c["count"] for c in channels.values()),
        "undecodable": undecodable,
        "channels": sorted(channels.values(), key=lambda c: c["key"]),
        "metadata": {k: reader.meta[k] for k in ("run_id", "robot", "host", "recorder",
                                                 "seed", "model_id", "model_file",
                                                 "config_file", "keys", "versions")
                     if k in reader.meta},
        "end_record": {k: end[k] for k in ("reason", "dropped", "undecodable", "clock_steps")
                       if k in end} if end else None,
        "models": sorted(reader.models),
        "episodes": [episodes[k] for k in sorted(episodes) if k > 0],
    }


def _iso(t_ns: int | None) -> str:
    if t_ns is None:
        return ""
    return datetime.fromtimestamp(t_ns / 1e9, UTC).isoformat(timespec="milliseconds")


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def format_info(info: dict) -> str:
    lines = [f"run:        {info['run_id'] or '(no run id)'} (robot {info['robot'] or '?'})"]
    for x in info["files"]:
        lines.append(f"file:       {x['path']} ({_size(x['bytes'])}"
                     f"{'' if x['finished'] else ', not finished'})")
    if info["truncated"]:
        lines.append(f"truncated:  {info['truncated']}")
    lines += [f"start:      {info['start']}", f"end:        {info['end']}",
              f"duration:   {info['duration_s']:.3f} s",
              f"messages:   {info['messages']}"]
    md = info["metadata"]
    if md.get("model_id"):
        lines.append(f"model:      {md['model_id']}"
                     + (f" ({md['model_file']})" if md.get("model_file") else ""))
    if "seed" in md:
        lines.append(f"seed:       {md['seed']}")
    if md.get("versions"):
        lines.append("versions:   " + ", ".join(f"{k} {v}" for k, v in md["versions"].items()))
    if info["models"]:
        lines.append(f"attached:   models {', '.join(info['models'])}")
    end = info["end_record"]
    lines.append("finished:   " + (f"{end.get('reason', '?')} ({end.get('dropped', 0)} dropped)"
                                   if end else "no end record (recorder did not finish)"))
    lines.append("channels:")
    width = max((len(c["key"]) for c in info["channels"]), default=10)
    for c in info["channels"]:
        rate = f"{c['rate_hz']:.2f} Hz" if c["rate_hz"] else "-"
        lines.append(f"  {c['key']:{width}s}  {c['count']:7d} msgs  {rate:>10s}  "
                     f"{_size(c['bytes']):>10s}  {c['schema'] or '(no schema)'} [msgpack]")
    lines.append(f"episodes:   {len(info['episodes'])}")
    for ep in info["episodes"]:
        acts = " ".join([*ep["initial"], *ep["actions"]]) or "-"
        dur = f"{ep['duration_s']:.2f} s" if ep["duration_s"] is not None else "-"
        label = "" if ep["label"] is None else f" label {ep['label']}"
        marks = f", resumed {ep['resumes']}x" if ep["resumes"] else ""
        end = ep["end"] if not ep["abnormal"] else f"{ep['end']} ABNORMAL" + (
            f" (no decision used {' '.join(ep['unobserved'])})" if ep["unobserved"] else "")
        lines.append(f"  {ep['episode']:3d}  {ep['object_id'] or '?':12s}{label}  {acts}  "
                     f"-> {end}  ({dur}, {ep['decisions']} decisions{marks})")
    abnormal = [ep for ep in info["episodes"] if ep["abnormal"]]
    if abnormal:
        lines.append(f"abnormal:   {len(abnormal)} episode(s) ended without a decision: "
                     + ", ".join(f"{ep['episode']} ({ep['abnormal']})" for ep in abnormal))
    return "\n".join(lines)
