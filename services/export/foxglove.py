"""A run file -> an MCAP file Foxglove opens and decodes (``saguri export --to foxglove``).

Written with the ``foxglove-sdk`` MCAP writer. Every bus key ``saguri/@v1/<robot>/<kind>/...``
becomes the topic ``/<robot>/<kind>/...`` with JSON messages and a JSON Schema generated from
their type (``shapes``): beliefs, decisions and bags in plottable shapes, the other messages as
on the wire. Camera frames go to ``/<robot>/camera/<action>/view<i>`` as ``foxglove.RawImage``
(protobuf, the SDK's schema); decisions and episode boundaries also go to ``/<robot>/log`` as
``foxglove.Log``. Log time = the recorded receive time. The run's metadata is copied.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import foxglove
import numpy as np
from foxglove.messages import Log, LogLevel, RawImage, Timestamp

from services.export import shapes
from shared.contract import ContractError, keys
from shared.contract import messages as m
from shared.recording import RunReader
from shared.recording import format as f

IMAGE_STREAMS = ("images", "image")


def topic(key: str) -> str:
    """``saguri/@v1/sim/features/v`` -> ``/sim/features/v``."""
    return "/" + key.removeprefix(f"{keys.ROOT}/")


def image_frames(raw: m.RawSensing) -> list[np.ndarray]:
    """The camera frames of a sensing: (H, W, 3) or (H, W) uint8 arrays."""
    for name in IMAGE_STREAMS:
        a = raw.data.get(name)
        if a is None or a.dtype != np.uint8:
            continue
        views = a if name == "images" else a[None]
        return [v for v in views if v.ndim == 2 or (v.ndim == 3 and v.shape[2] in (1, 3, 4))]
    return []


def raw_image(frame: np.ndarray, stamp_ns: int, frame_id: str) -> RawImage:
    h, w = frame.shape[:2]
    channels = 1 if frame.ndim == 2 else frame.shape[2]
    encoding = {1: "mono8", 3: "rgb8", 4: "rgba8"}[channels]
    return RawImage(timestamp=Timestamp(sec=stamp_ns // 10**9, nsec=stamp_ns % 10**9),
                    frame_id=frame_id, width=w, height=h, encoding=encoding,
                    step=w * channels, data=np.ascontiguousarray(frame).tobytes())


class Channels:
    """The channels of an export or a live server, made on first use, all in one foxglove
    ``Context``."""

    def __init__(self, context: foxglove.Context):
        self.context = context
        self.json: dict[str, foxglove.Channel] = {}
        self.images: dict[str, foxglove.channels.RawImageChannel] = {}
        self.log_channels: dict[str, foxglove.channels.LogChannel] = {}

    def json_channel(self, name: str, tp: type, message_type: str) -> foxglove.Channel:
        ch = self.json.get(name)
        if ch is None:
            ch = self.json[name] = foxglove.Channel(
                name, schema=foxglove.Schema(name=f"saguri.{tp.__name__}",
                                             encoding="jsonschema",
                                             data=shapes.schema(tp).encode()),
                message_encoding="json", context=self.context,
                metadata={"saguri_message": message_type})
        return ch

    def image(self, name: str):
        if name not in self.images:
            self.images[name] = foxglove.channels.RawImageChannel(name, context=self.context)
        return self.images[name]

    def log(self, name: str):
        if name not in self.log_channels:
            self.log_channels[name] = foxglove.channels.LogChannel(name, context=self.context)
        return self.log_channels[name]


def _text(msg: m.Message) -> tuple[str, str] | None:
    """(name, text) of a log line for a decision or an episode event."""
    h = msg.header
    if isinstance(msg, m.Decision):
        what = msg.action or f"stop ({msg.reason or 'stop'})"
        gains = ", ".join(f"{a} {g.value:.3f}" for a, g in
                          sorted(msg.gains.items(), key=lambda kv: -kv[1].value))
        return "decision", (f"episode {h.episode} step {h.step}: {what} [{msg.policy}] "
                            f"IG {gains or '-'}")
    if isinstance(msg, m.EpisodeEvent):
        return "episode", (f"episode {h.episode} {msg.event}: {msg.object_id}"
                           + (f" ({msg.reason})" if msg.reason else "")
                           + (f" ABNORMAL {msg.abnormal}" if msg.abnormal else ""))
    return None


def export_foxglove(run: str | Path, out: str | Path, overwrite: bool = False,
                    names: list[str] | None = None) -> Counter:
    """Write the Foxglove MCAP of ``run``; counts per output kind (``json``, ``image``,
    ``log``, ``rejected`` undecodable messages, ``skipped`` off-contract keys)."""
    reader = RunReader(run)
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (give --overwrite to replace it)")
    counts: Counter = Counter()
    context = foxglove.Context()
    channels = Channels(context)
    writer = foxglove.open_mcap(str(out), allow_overwrite=overwrite, context=context)
    try:
        for rec in reader.records():
            if rec.message_type is None:
                counts["skipped"] += 1
                continue
            try:
                msg = rec.decode()
            except (ContractError, f.RunFileError):
                counts["rejected"] += 1
                continue
            write_message(channels, rec.key, rec.log_time_ns, msg, counts, names)
        meta = {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=str)
                for k, v in reader.meta.items()}
        if meta:
            writer.write_metadata(f.META_RUN, meta)
    finally:
        writer.close()
    return counts


def write_message(channels: Channels, key: str, t: int, msg: m.Message, counts: Counter,
                  names: list[str] | None = None) -> None:
    """Log ``msg`` of bus key ``key``, received at ``t`` (ns), on its Foxglove channels."""
    name = topic(key)
    if isinstance(msg, m.RawSensing):
        frames = image_frames(msg)
        image_topics = []
        for i, frame in enumerate(frames):
            img_topic = f"/{msg.header.robot}/camera/{msg.action}/view{i}"
            channels.image(img_topic).log(
                raw_image(frame, msg.header.stamp_ns, f"camera/{msg.action}/view{i}"),
                log_time=t)
            image_topics.append(img_topic)
            counts["image"] += 1
        skip = set(IMAGE_STREAMS) if frames else set()
        out, tp = shapes.raw(msg, image_topics, skip), shapes.RawOut
    elif isinstance(msg, m.BeliefMsg):
        out, tp = shapes.belief(msg, names or msg.categories), shapes.BeliefOut
    elif isinstance(msg, m.Decision):
        out, tp = shapes.decision(msg), shapes.DecisionOut
    elif isinstance(msg, m.Features):
        out, tp = shapes.features(msg), shapes.FeaturesOut
    else:
        out, tp = msg, type(msg)
    channels.json_channel(name, tp, type(msg).__name__).log(shapes.to_builtins(out),
                                                            log_time=t)
    counts["json"] += 1
    line = _text(msg)
    if line is not None:
        h = msg.header
        channels.log(f"/{h.robot}/log").log(Log(
            timestamp=Timestamp(sec=h.stamp_ns // 10**9, nsec=h.stamp_ns % 10**9),
            level=LogLevel.Info, message=line[1], name=line[0]), log_time=t)
        counts["log"] += 1
